"""Shared fixtures. FMUs are always built into pytest's temporary folders, never into fmus/."""
import pytest

from pendubot.build import FMU_SOURCES, build_all
from pendubot.harness import FmuHarness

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
