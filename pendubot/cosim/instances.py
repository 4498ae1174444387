"""The FMUs of a scenario as the master loads them: FmuInstance (pendubot.fmi.instance) with loading mistakes as
ScenarioErrors, variables looked up with a "did you mean", the ModelStructure dependencies, and one extraction per
FMU file and process (and one read of its model description)."""
import atexit
import difflib
import shutil
import tempfile

from fmpy import extract, read_model_description

from pendubot.cosim.scenario import ScenarioError
from pendubot.fmi.instance import FmuInstance


class Instance(FmuInstance):
    """One FMU of the scenario (pendubot.fmi.instance.FmuInstance): loading mistakes are ScenarioErrors, and it is
    extracted once per process."""

    def __init__(self, name, path):
        try:
            description = described(path)
        except Exception as exc:
            raise ScenarioError(f"component {name}: {path} is not a valid FMU ({exc})") from None
        if description.coSimulation is None:
            raise ScenarioError(f"component {name}: {path.name} is not a co-simulation FMU")
        if description.fmiVersion != "2.0":
            raise ScenarioError(f"component {name}: {path.name} is FMI {description.fmiVersion}; "
                                "this master runs FMI 2.0 co-simulation FMUs")
        super().__init__(path, name, description)
        self.unzip_dir = None

    def instantiate(self):
        self.unzip_dir = extracted(self.path)
        super().instantiate(self.unzip_dir)

    def variable(self, var_name, scenario=None, key=()):
        try:
            return self.variables[var_name]
        except KeyError:
            close = [n for n in self.variables if n.lower() == var_name.lower()] or difflib.get_close_matches(
                var_name, list(self.variables), n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            msg = (f"component {self.name} ({self.path.name}) has no variable {var_name!r}{hint}; "
                   f"its inputs: {self.names('input')}, outputs: {self.names('output')}, "
                   f"parameters: {self.names('parameter')}")
            raise (scenario.error(key, msg) if scenario else ScenarioError(msg)) from None

    def names(self, causality):
        return [v.name for v in self.description.modelVariables if v.causality == causality]

    def output_dependencies(self):
        """output name -> set of input names it depends on directly (all inputs when not declared)."""
        inputs = set(self.names("input"))
        return {u.variable.name: (inputs if u.dependencies is None else
                                  {d.name for d in u.dependencies if d.causality == "input"})
                for u in self.description.outputs}

    def feedthrough_inputs(self):
        return set().union(*self.output_dependencies().values()) if self.description.outputs else set()

    def free(self):
        try:
            super().free()
        except Exception:   # freeing runs in the master's finally: it must not hide the run's own error
            pass


_EXTRACTED = {}     # file key -> folder, one per FMU file and process
_DESCRIPTIONS = {}  # file key -> fmpy ModelDescription (read, never changed)


def _file_key(path):
    stat = path.stat()
    return (str(path.resolve()), stat.st_size, stat.st_mtime_ns)


def described(path):
    """The FMU's model description, read once per FMU file and process (a sweep worker runs many runs)."""
    key = _file_key(path)
    if key not in _DESCRIPTIONS:
        _DESCRIPTIONS[key] = read_model_description(str(path))
    return _DESCRIPTIONS[key]


def extracted(path):
    """The folder an FMU is extracted to, once per process: runs after the first reuse it (no unzip, and no new
    resources folder on sys.path for pythonfmu FMUs, whose Python modules stay loaded anyway). Removed at exit."""
    key = _file_key(path)
    if key not in _EXTRACTED:
        folder = tempfile.mkdtemp(prefix=f"pendubot_{path.stem}_")
        _EXTRACTED[key] = extract(str(path), unzipdir=folder)
        atexit.register(shutil.rmtree, folder, True)
    return _EXTRACTED[key]
