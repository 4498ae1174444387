"""Pendubot LQG co-simulation component set: FMU build, offline design, FMU test harness, scenario runner."""
from pathlib import Path

__version__ = "0.1.0"

PACKAGE_DIR = Path(__file__).resolve().parent
ROOT = PACKAGE_DIR.parent  # the checkout: the FMUs' sources (plant_src/, controller_src/, native/) are there
CHECKOUT = (ROOT / "pyproject.toml").is_file()   # else an installed package (`pip install .`), in site-packages
# The FMUs and the shipped scenarios: the checkout's top-level folders, or the copies an installed package
# carries (pyproject.toml maps fmus/ and scenarios/ to pendubot/data/), so `pip install .` works from any folder.
DATA_ROOT = ROOT if CHECKOUT else PACKAGE_DIR / "data"
FMU_DIR = DATA_ROOT / "fmus"
SCENARIO_DIR = DATA_ROOT / "scenarios"
# The FMUs' sources (plant_src/, controller_src/, fmu_runtime/, native/): the checkout's top-level folders, or the
# copies an installed package carries as pendubot/src/ (the wheel's only top-level package is pendubot), imported
# there as pendubot.src.plant_src ... (SOURCE_PACKAGE + "plant_src"); pendubot.sources hands out their modules.
SOURCE_ROOT = ROOT if CHECKOUT else PACKAGE_DIR / "src"
SOURCE_PACKAGE = "" if CHECKOUT else "pendubot.src."
# Where `pendubot build` writes by default: the checkout's fmus/ and cross-check/, else the current folder's.
BUILD_ROOT = ROOT if CHECKOUT else Path(".")


class _CheckoutSources:
    """Finds the checkout's plant_src/, controller_src/ and fmu_runtime/ as top-level packages when nothing else on
    the path does: an editable install maps only what the wheel has (pendubot), so a command or test run outside
    the checkout's folder would not find them. Last on sys.meta_path; a checkout only."""
    NAMES = ("fmu_runtime", "plant_src", "controller_src")

    @classmethod
    def find_spec(cls, name, path=None, target=None):
        if name not in cls.NAMES:
            return None
        from importlib.machinery import PathFinder
        return PathFinder.find_spec(name, [str(ROOT)])


if CHECKOUT:
    import sys as _sys
    if not any(getattr(f, "__name__", "") == "_CheckoutSources" for f in _sys.meta_path):
        _sys.meta_path.append(_CheckoutSources)
