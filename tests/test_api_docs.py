"""The public API that README.md and docs/*.md show is documented in numpydoc style, as python-control is.

What is checked: every function, class and method the documents show, found two ways:
- in the documents themselves: every `from pendubot... import X` and every `pendubot.a.b.c` written in a code block
  or an inline code span, every method called on an object made from such a class in a code block (`with
  FmuHarness(...) as fmu: fmu.set(...)`) and every method a code block's class overrides from one (`class
  PeakTorque(Observer): def on_step`), so that a name newly shown in the docs is checked without a change here;
- PROSE: the ones the documents name only in prose (`Master(scenario, algorithm=...)`, "the four methods of
  `Algorithm`", `slave_class`).

Each one's docstring must have:
- a one-line summary, then a blank line or nothing;
- `Parameters` listing exactly the parameters of its signature (a class: those of its `__init__`; self and cls
  left out; `*args` and `**kwargs` by those names), each as `name : type`, and a parameter in seconds (`..._s`)
  saying so;
- `Returns` if the code returns a value, `Yields` if it yields;
- `Raises` listing every exception of the project's (a PendubotError) that its own code raises, those in RAISES
  (what the documents say a call raises, though it raises them through the functions it calls), and only classes
  that exist.
The parser is the small one below (numpydoc is not a dependency): a section is a title line underlined with dashes;
an entry is a line that is not indented.
"""
import ast
import builtins
import dataclasses
import enum
import importlib
import inspect
import re
import textwrap

import pytest

from pendubot import ROOT
from pendubot.errors import PendubotError

pytestmark = pytest.mark.fast   # imports only: no FMU is loaded

DOCS = [ROOT / "README.md"] + sorted((ROOT / "docs").glob("*.md"))

# Named in the documents' prose as things to call or to derive from (dotted: module, then the object's path in it).
PROSE = [
    "pendubot.run.runner.run_scenario", "pendubot.run.runner.RunResult",
    "pendubot.cosim.scenario.load_scenario", "pendubot.cosim.scenario.Scenario",
    "pendubot.sweep.run.run_sweep", "pendubot.sweep.run.SweepResult", "pendubot.sweep.spec.load_sweep",
    "pendubot.sweep.store.read_rows",
    "pendubot.sweep.executors.InlineExecutor", "pendubot.sweep.executors.LocalPoolExecutor",
    "pendubot.sweep.executors.DaskExecutor", "pendubot.sweep.executors.make_executor",
    "pendubot.sweep.executors.InlineExecutor.run", "pendubot.sweep.executors.LocalPoolExecutor.run",
    "pendubot.sweep.executors.DaskExecutor.run",
    "pendubot.fmi.harness.FmuHarness.initialize", "pendubot.fmi.harness.FmuHarness.set",
    "pendubot.fmi.harness.FmuHarness.get", "pendubot.fmi.harness.FmuHarness.step",
    "pendubot.fmi.harness.FmuHarness.do_step", "pendubot.fmi.harness.FmuHarness.terminate",
    "pendubot.fmi.harness.FmuHarness.errors", "pendubot.fmi.harness.FmuHarness.close",
    "pendubot.cosim.master.Master", "pendubot.cosim.master.Master.run", "pendubot.cosim.master.Master.value",
    "pendubot.cosim.master.Master.read_outputs", "pendubot.cosim.master.Master.write_inputs",
    "pendubot.cosim.master.SimulationError",
    "pendubot.cosim.algorithms.Algorithm", "pendubot.cosim.algorithms.Algorithm.initialize",
    "pendubot.cosim.algorithms.Algorithm.at_point", "pendubot.cosim.algorithms.Algorithm.after_steps",
    "pendubot.cosim.algorithms.Algorithm.at_end", "pendubot.cosim.algorithms.SampledData",
    "pendubot.cosim.algorithms.Jacobi", "pendubot.cosim.algorithms.algorithm_for",
    "pendubot.cosim.observers.Observer", "pendubot.cosim.observers.Observer.on_start",
    "pendubot.cosim.observers.Observer.on_step", "pendubot.cosim.observers.Observer.on_end",
    "pendubot.cosim.observers.Manipulator", "pendubot.cosim.observers.Manipulator.before_exchange",
    "pendubot.cosim.observers.Manipulator.transform", "pendubot.cosim.events.TimedEvents",
    "pendubot.src.fmu_runtime.component.Component", "pendubot.src.fmu_runtime.component.Component.begin",
    "pendubot.src.fmu_runtime.component.integer", "pendubot.src.fmu_runtime.component.select",
    "pendubot.src.fmu_runtime.guarded_slave.slave_class",
    "pendubot.batch.master.BatchMaster", "pendubot.batch.components.BatchComponent",
    "pendubot.errors.PendubotError", "pendubot.errors.UsageError", "pendubot.errors.UnknownName",
    "pendubot.errors.FmuError", "pendubot.errors.EnvironmentFault",
    "pendubot.cosim.scenario.ScenarioError", "pendubot.sweep.spec.SweepError",
    "pendubot.interop.ssp_export.export_ssp",
    "pendubot.run.outcome.Outcome", "pendubot.run.outcome.judge",
    "pendubot.shipped.resolve",
]

# What the documents say a call raises for a user's mistakes, raised deeper down than its own code.
RAISES = {
    "pendubot.run.runner.run_scenario": {"ScenarioError", "UsageError", "EnvironmentFault"},
    "pendubot.cosim.scenario.load_scenario": {"ScenarioError"},
    "pendubot.sweep.run.run_sweep": {"SweepError", "EnvironmentFault"},
    "pendubot.sweep.spec.load_sweep": {"SweepError"},
    "pendubot.interop.ssp_import.import_ssp": {"ScenarioError"},
    "pendubot.interop.ssp_export.export_ssp": {"ScenarioError"},
    "pendubot.cosim.algorithms.algorithm_for": {"UsageError"},
}

SECTION = re.compile(r"^(\w[\w ]*)\n(-+)$", re.M)
NAME = re.compile(r"\*{0,2}[A-Za-z_]\w*")


# ---- what the documents show

def _blocks(text):
    """The code blocks of a markdown text (fenced, or indented by four spaces), dedented."""
    lines = text.split("\n")
    blocks, i = [], 0
    while i < len(lines):
        fence = re.match(r"^(\s*)```", lines[i])
        if fence:
            j = i + 1
            while j < len(lines) and not re.match(r"^\s*```", lines[j]):
                j += 1
            blocks.append(textwrap.dedent("\n".join(lines[i + 1:j])))
            i = j + 1
        elif lines[i].startswith("    ") and (i == 0 or not lines[i - 1].strip()):
            j = i
            while j < len(lines) and (lines[j].startswith("    ") or not lines[j].strip()):
                j += 1
            blocks.append(textwrap.dedent("\n".join(lines[i:j])))
            i = j
        else:
            i += 1
    return blocks


def _spans(text):
    """The inline code spans of a markdown text, code blocks left out."""
    prose = re.sub(r"```.*?```", "", text, flags=re.S)
    prose = "\n".join(line for line in prose.split("\n") if not line.startswith("    "))
    return re.findall(r"`([^`\n]+)`", prose)


def _dotted(node):
    """'a.b.c' for an attribute chain on a name, else None."""
    parts = []
    while isinstance(node, ast.Attribute):
        parts.append(node.attr)
        node = node.value
    if isinstance(node, ast.Name):
        return ".".join([node.id] + parts[::-1])
    return None


def _names_in_code(tree):
    """Dotted paths (module path, then attributes) of what a parsed code block uses from pendubot."""
    found, local = set(), {}           # local: a name in the block -> the dotted path it stands for
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.split(".")[0] == "pendubot":
            for alias in node.names:
                local[alias.asname or alias.name] = f"{node.module}.{alias.name}"
                found.add(f"{node.module}.{alias.name}")
        elif isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.split(".")[0] == "pendubot":
                    local[(alias.asname or alias.name).split(".")[0]] = alias.asname and alias.name or "pendubot"
    instances = {}                      # a variable -> the path of the class it was made from
    for node in ast.walk(tree):
        made = []
        if isinstance(node, ast.Assign) and isinstance(node.value, ast.Call):
            made = [(t, node.value.func) for t in node.targets if isinstance(t, ast.Name)]
        elif isinstance(node, (ast.With, ast.AsyncWith)):
            made = [(item.optional_vars, item.context_expr.func) for item in node.items
                    if isinstance(item.optional_vars, ast.Name) and isinstance(item.context_expr, ast.Call)]
        for target, func in made:
            dotted = _dotted(func)
            if dotted and dotted.split(".")[0] in local:
                instances[target.id] = local[dotted.split(".")[0]] + dotted[len(dotted.split(".")[0]):]
        if isinstance(node, ast.ClassDef):
            for base in node.bases:
                dotted = _dotted(base)
                if dotted and dotted.split(".")[0] in local:
                    path = local[dotted.split(".")[0]] + dotted[len(dotted.split(".")[0]):]
                    for item in node.body:
                        if isinstance(item, ast.FunctionDef) and not item.name.startswith("__"):
                            found.add(f"{path}.{item.name}?")    # '?': only if the base has it
    for node in ast.walk(tree):
        dotted = _dotted(node) if isinstance(node, ast.Attribute) else None
        if not dotted:
            continue
        head, _, rest = dotted.partition(".")
        if head in instances:
            found.add(f"{instances[head]}.{rest.split('.')[0]}?")
        elif head in local:
            found.add(f"{local[head]}.{rest}")
    return found


def shown_in_docs():
    """Every dotted path the documents' code blocks and code spans use from pendubot."""
    found = set()
    for doc in DOCS:
        text = doc.read_text()
        for code in _blocks(text) + _spans(text):
            try:
                found |= _names_in_code(ast.parse(code))
            except SyntaxError:
                pass
        for span in _spans(text):
            found |= set(re.findall(r"\bpendubot(?:\.\w+)+", span))
    return found


def resolve(path):
    """The object a dotted path names (the longest importable module, then attributes), or None."""
    optional = path.endswith("?")
    parts = path.rstrip("?").split(".")
    for i in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:i]))
        except ImportError:
            continue
        for name in parts[i:]:
            obj = inspect.getattr_static(obj, name, None) if inspect.isclass(obj) else getattr(obj, name, None)
            if obj is None:
                return None
        if isinstance(obj, (staticmethod, classmethod)):
            obj = obj.__func__
        return obj
    assert optional, f"{path} names nothing importable"
    return None


def documented_api():
    """{dotted path: object} of every function, method and class to check."""
    api = {}
    for path in sorted(shown_in_docs()) + PROSE:
        obj = resolve(path)
        if inspect.isclass(obj) or inspect.isfunction(obj):
            qualified = f"{obj.__module__}.{obj.__qualname__}"
            if qualified.startswith("pendubot.") and "<locals>" not in qualified:
                api.setdefault(qualified, obj)
    return api


API = documented_api()


# ---- the docstring

def sections(doc):
    """{title: [(entry line, description lines)]} of a numpydoc docstring, and its summary."""
    found = {}
    matches = list(SECTION.finditer(doc))
    for m, following in zip(matches, matches[1:] + [None]):
        if len(m.group(2)) != len(m.group(1)):
            raise ValueError(f"the dashes under {m.group(1)!r} are not as long as it")
        body = doc[m.end():following.start() if following else len(doc)].strip("\n")
        entries = []
        for line in body.split("\n"):
            if line and not line[0].isspace():
                entries.append((line, []))
            elif line.strip() and entries:
                entries[-1][1].append(line.strip())
        found[m.group(1)] = entries
    return found


def _own_code(obj):
    """The ast nodes of a function's body (a class: its __init__'s), nested functions and classes left out."""
    func = obj.__dict__.get("__init__") if inspect.isclass(obj) else obj
    if not inspect.isfunction(func):
        return [], {}
    try:
        tree = ast.parse(textwrap.dedent(inspect.getsource(func)))
    except OSError:                            # made at run time (a dataclass's __init__)
        return [], func.__globals__
    nodes, todo = [], list(tree.body[0].body)
    while todo:
        node = todo.pop()
        nodes.append(node)
        if not isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda, ast.ClassDef)):
            todo.extend(ast.iter_child_nodes(node))
    return nodes, func.__globals__


def _parameters(obj):
    if inspect.isclass(obj):
        if issubclass(obj, enum.Enum):          # made by value, not by calling it with parameters
            return []
        init = next((k.__dict__["__init__"] for k in obj.__mro__ if "__init__" in k.__dict__), None)
        if not inspect.isfunction(init):       # an exception's or object's own
            return []
    try:
        signature = inspect.signature(obj)
    except (TypeError, ValueError):
        return []
    names = []
    for p in signature.parameters.values():
        if p.name in ("self", "cls"):
            continue
        names.append({p.VAR_POSITIONAL: "*", p.VAR_KEYWORD: "**"}.get(p.kind, "") + p.name)
    return names


def _exception(name, namespace):
    obj = namespace.get(name, getattr(builtins, name, None))
    if obj is None:
        for module in ("pendubot.errors", "pendubot.cosim.scenario", "pendubot.sweep.spec", "pendubot.cosim.master"):
            obj = getattr(importlib.import_module(module), name, obj)
    return obj if inspect.isclass(obj) and issubclass(obj, BaseException) else None


def problems(path, obj):
    """What the docstring of one object lacks, as sentences."""
    doc = inspect.getdoc(obj) if obj.__doc__ else None
    if not doc:
        return ["no docstring"]
    found = []
    lines = doc.split("\n")
    if not lines[0].strip() or (len(lines) > 1 and lines[1].strip()):
        found.append("no one-line summary (a first line, then a blank line)")
    try:
        parts = sections(doc)
    except ValueError as e:
        return [str(e)]
    nodes, namespace = _own_code(obj)

    # Parameters
    wanted = _parameters(obj)
    title = "Parameters"
    if dataclasses.is_dataclass(obj) and "Attributes" in parts and "Parameters" not in parts:
        title = "Attributes"
    documented = []
    for entry, description in parts.get(title, []):
        names, _, kind = entry.partition(" : ")
        for name in names.split(","):
            documented.append(name.strip())
            if not kind.strip():
                found.append(f"parameter {name.strip()} has no type (`name : type`)")
            if name.strip().endswith("_s") and "second" not in (kind + " ".join(description)).lower():
                found.append(f"parameter {name.strip()} does not say it is in seconds")
    if wanted and title not in parts:
        found.append(f"no Parameters section (the parameters are {', '.join(wanted)})")
    elif documented != wanted:
        missing = [n for n in wanted if n not in documented]
        extra = [n for n in documented if n not in wanted]
        if missing:
            found.append(f"parameters not documented: {', '.join(missing)}")
        if extra:
            found.append(f"documented parameters it does not have: {', '.join(extra)}")
        if not missing and not extra:
            found.append(f"parameters documented out of order: {', '.join(documented)}, not {', '.join(wanted)}")

    # Returns / Yields
    if not inspect.isclass(obj):
        returns = any(isinstance(n, ast.Return) and n.value is not None
                      and not (isinstance(n.value, ast.Constant) and n.value.value is None) for n in nodes)
        yields = any(isinstance(n, (ast.Yield, ast.YieldFrom)) for n in nodes)
        if yields and "Yields" not in parts:
            found.append("it yields, and there is no Yields section")
        elif returns and not yields and "Returns" not in parts:
            found.append("it returns a value, and there is no Returns section")

    # Raises
    raised = set(RAISES.get(path, ()))
    for n in nodes:
        if isinstance(n, ast.Raise) and n.exc is not None:
            exc = n.exc.func if isinstance(n.exc, ast.Call) else n.exc
            cls = _exception(exc.id, namespace) if isinstance(exc, ast.Name) else None
            if cls is not None and issubclass(cls, PendubotError):
                raised.add(cls.__name__)
    listed = {}
    for entry, _ in parts.get("Raises", []):
        for name in entry.split(","):
            name = name.strip()
            cls = _exception(name, namespace)
            if cls is None:
                found.append(f"Raises lists {name}, which is no exception class it can reach")
            listed[name] = cls
    for name in sorted(raised):
        cls = _exception(name, namespace)
        if not any(name == n or (cls is not None and c is not None and (issubclass(cls, c) or issubclass(c, cls)))
                   for n, c in listed.items()):
            found.append(f"Raises does not list {name}")
    return found


def test_the_docs_show_an_api():
    """The collection finds what the documents show (so that an empty collection cannot pass)."""
    shown = shown_in_docs()
    for path in ("pendubot.run.runner.run_scenario", "pendubot.sweep.run_sweep", "pendubot.fmi.harness.FmuHarness",
                 "pendubot.src.fmu_runtime.component.Component", "pendubot.cosim.observers.Observer",
                 "pendubot.src.fmu_runtime.component.Component.problems?",
                 "pendubot.fmi.harness.FmuHarness.initialize?", "pendubot.interop.ssp_import.import_ssp"):
        assert path in shown, path
    assert len(API) >= len(PROSE)


def test_the_modules_the_docs_name_say_what_they_hold():
    modules = {path: resolve(path) for path in shown_in_docs() if inspect.ismodule(resolve(path))}
    assert "pendubot.shipped" in modules
    assert not [path for path, module in modules.items() if not (module.__doc__ or "").strip()]


def test_a_name_new_in_the_docs_is_collected():
    code = ast.parse("from pendubot.cosim.master import Master\n"
                     "class Mine(Master):\n    def run(self):\n        pass\n"
                     "m = Master(scenario)\nm.value(a, b)\npendubot.sweep.spec.load_sweep('x')\n")
    assert _names_in_code(code) >= {"pendubot.cosim.master.Master", "pendubot.cosim.master.Master.run?",
                                    "pendubot.cosim.master.Master.value?"}


@pytest.mark.parametrize("path", sorted(API))
def test_docstring(path):
    found = problems(path, API[path])
    assert not found, f"{path}: " + "; ".join(found)


def test_the_check_fails_for_an_undocumented_parameter():
    def f(a, step_s, *args, flag=False, **kwargs):
        """Do something.

        Parameters
        ----------
        a : float
            The angle [rad].
        step_s : float
            The step [seconds].
        *args : float
            More.
        **kwargs : float
            Named.

        Returns
        -------
        float
        """
        if a:
            raise PendubotError("no")
        return a

    assert problems("f", f) == ["parameters not documented: flag", "Raises does not list PendubotError"]
    documented = inspect.cleandoc(f.__doc__) + "\n"   # the compiler of Python 3.13 and later dedents docstrings itself
    f.__doc__ = documented.replace("[seconds]", "")
    assert "parameter step_s does not say it is in seconds" in problems("f", f)
    f.__doc__ = documented.replace("Returns", "Result")
    assert problems("f", f) == ["the dashes under 'Result' are not as long as it"]
    f.__doc__ = documented.replace("Returns\n-------\nfloat\n", "")
    assert "it returns a value, and there is no Returns section" in problems("f", f)
    f.__doc__ = documented + "\nRaises\n------\nNoSuchError\n    Never.\n"
    assert "Raises lists NoSuchError, which is no exception class it can reach" in problems("f", f)
    f.__doc__ = documented.replace("a : float\n", "a\n", 1)
    assert "parameter a has no type (`name : type`)" in problems("f", f)
