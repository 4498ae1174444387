"""Shared fixtures. FMUs are always built into pytest's temporary folders, never into fmus/."""
import shutil
import signal
import zipfile

import pytest

from pendubot.build.fmus import FMU_SOURCES, build_all
from pendubot.fmi.harness import FmuHarness

MODELS = tuple(source.model for source in FMU_SOURCES)  # PendubotPlant, NoiseSource, KalmanEstimator, LqrGain


@pytest.fixture(scope="session")
def built_fmus(tmp_path_factory):
    """A fresh build of the four FMUs from the current sources: model name -> Path of the .fmu."""
    dest = tmp_path_factory.mktemp("built_fmus")
    paths = build_all(dest, log=lambda message: None)
    fmus = {path.stem: path for path in paths}
    assert sorted(fmus) == sorted(MODELS), f"build_all built {sorted(fmus)}, expected {sorted(MODELS)}"
    return fmus


@pytest.fixture
def open_fmu(built_fmus):
    """Factory: open_fmu("LqrGain", **harness_kwargs) -> FmuHarness on the fresh build; all are closed afterwards.

    A test may close a harness itself (closing twice is a no-op). Closing is part of every test: a failure to
    terminate or free an instance fails the test at teardown.
    """
    opened = []

    def open_(model, **kwargs):
        harness = FmuHarness(built_fmus[model], **kwargs)
        opened.append(harness)
        return harness

    yield open_
    for harness in reversed(opened):
        harness.close()


@pytest.fixture(scope="session")
def c_tools(tmp_path_factory):
    """The proxy, the C test host (fmi2_host) and the C fuzz host (fmi2_fuzz) compiled from native/ into a
    temporary folder; returns that folder. No Python is linked into the hosts."""
    if shutil.which("gcc") is None or shutil.which("make") is None:
        pytest.skip("gcc and make are needed to compile the C hosts in native/")
    from pendubot.build import native_proxy
    out = tmp_path_factory.mktemp("c_tools")
    native_proxy.compile_proxy(out)
    return out


def unzip_fmu(fmu, dest):
    """Extract an FMU; returns (folder, model identifier, GUID, {variable name: (value reference, type,
    causality)}), what a C host needs to load it."""
    from fmpy import read_model_description
    with zipfile.ZipFile(fmu) as archive:
        archive.extractall(dest)
    description = read_model_description(str(fmu))
    variables = {v.name: (v.valueReference, v.type, v.causality) for v in description.modelVariables}
    return dest, description.coSimulation.modelIdentifier, description.guid, variables


def host_spec_of(fmu, dest):
    """Extract an FMU for native/fmi2_host; returns (its argument DIR:MODEL:GUID:VRS with the Real outputs, their
    names)."""
    folder, model, guid, variables = unzip_fmu(fmu, dest)
    outputs = [n for n, (_, kind, causality) in variables.items() if causality == "output" and kind == "Real"]
    return f"{folder}:{model}:{guid}:{','.join(str(variables[n][0]) for n in outputs)}", outputs


@pytest.fixture(scope="session")
def unzip():
    """unzip_fmu as a fixture."""
    return unzip_fmu


@pytest.fixture(scope="session")
def host_spec():
    """host_spec_of as a fixture."""
    return host_spec_of


def _sigint_default():
    signal.signal(signal.SIGINT, signal.SIG_DFL)


@pytest.fixture
def sigint_as_in_a_terminal():
    """Ctrl-C as an interactive user has it, also where the test run itself ignores SIGINT (a background job):
    Python's KeyboardInterrupt handler in this process for the test; returns a preexec_fn that gives a child
    process the default disposition (Python then installs its handler there too)."""
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    yield _sigint_default
    signal.signal(signal.SIGINT, previous)
