"""Shared fixtures. FMUs are always built into pytest's temporary folders, never into fmus/.

Optional tools: a test that needs a tool the machine may lack calls require_or_skip(variable, reason). It skips,
or fails when the variable is set (.ci/run sets every one of them, so that a missing tool fails CI instead of
leaving a tier untested):

| variable | tools | tier |
|---|---|---|
| PENDUBOT_REQUIRE_C_TOOLS | gcc, make, binutils (nm, objdump, readelf, objcopy) | the C hosts and fuzzer, the proxy |
| PENDUBOT_REQUIRE_FMI_SIM | fmi-sim (cargo install fmi-sim) | the fmi-sim runs |
| PENDUBOT_REQUIRE_VALGRIND | valgrind | the memcheck of a whole C-host run |
| PENDUBOT_REQUIRE_SHARED_LIBPYTHON | a shared libpython of the running Python | the proxy's libpython override |
| PENDUBOT_REQUIRE_LIBCOSIM | the libcosimpy module | libcosim runs of the exported SSPs |
| PENDUBOT_REQUIRE_DASK | the distributed module | sweeps on Dask |
| PENDUBOT_REQUIRE_ECOS | the ecospy module and its library | ecos runs of the exported SSPs |

The last three are Python packages, which their own test files skip on (pytest.importorskip, or any skip whose
reason names the package): pytest_runtest_makereport below turns such a skip into a failure when the variable is
set.

Markers (pyproject.toml): `fmu` is given here to every test that uses the FMUs built from the sources (the
built_fmus fixture, directly or through another fixture); `slow` is written on the tests that take longest.
"""
import os
import shutil
import signal
import zipfile

import pytest

from pendubot.build.fmus import FMU_SOURCES, build_all
from pendubot.fmi.harness import FmuHarness

MODELS = tuple(source.model for source in FMU_SOURCES)  # the eight FMUs: PendubotPlant, NoiseSource, ...
REQUIRED_MODULES = {"PENDUBOT_REQUIRE_LIBCOSIM": "libcosimpy", "PENDUBOT_REQUIRE_DASK": "distributed",
                    "PENDUBOT_REQUIRE_ECOS": "ecospy"}
REQUIRE_VARIABLES = ("PENDUBOT_REQUIRE_C_TOOLS", "PENDUBOT_REQUIRE_FMI_SIM", "PENDUBOT_REQUIRE_VALGRIND",
                     "PENDUBOT_REQUIRE_SHARED_LIBPYTHON", *REQUIRED_MODULES)


def require_or_skip(variable, reason):
    """Skip the calling test (or fixture) because of `reason`, a missing tool; fail instead when the environment
    variable `variable` is set to anything but "" or "0"."""
    assert variable in REQUIRE_VARIABLES, f"{variable} is not one of conftest.REQUIRE_VARIABLES"
    if _required(variable):
        pytest.fail(f"{reason}; {variable} is set, so this test must run, not skip", pytrace=False)
    pytest.skip(f"{reason} (set {variable}=1 to make this a failure)")


def require_tools(variable, *tools, why=""):
    """require_or_skip unless every program in `tools` is on PATH."""
    missing = [tool for tool in tools if shutil.which(tool) is None]
    if missing:
        require_or_skip(variable, f"{', '.join(missing)} not on PATH{why}")


def _required(variable):
    return os.environ.get(variable, "") not in ("", "0")


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    """A skip because a required Python package is missing (its reason names the package) fails instead."""
    report = (yield).get_result()
    if report.skipped and isinstance(report.longrepr, tuple) and len(report.longrepr) == 3:
        reason = str(report.longrepr[2])
        for variable, module in REQUIRED_MODULES.items():
            if module in reason and _required(variable):
                report.outcome = "failed"
                report.longrepr = f"{reason}; {variable} is set, so this test must run, not skip"


def pytest_collection_modifyitems(config, items):
    for item in items:
        if "built_fmus" in getattr(item, "fixturenames", ()):
            item.add_marker(pytest.mark.fmu)


@pytest.fixture(scope="session")
def built_fmus(tmp_path_factory):
    """A fresh build of the eight FMUs from the current sources: model name -> Path of the .fmu."""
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
    require_tools("PENDUBOT_REQUIRE_C_TOOLS", "gcc", "make", why=": they compile the C hosts in native/")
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
