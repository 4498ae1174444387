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
# copies an installed package carries as pendubot/src/ (the wheel's only top-level package is pendubot). Both are
# imported as pendubot.src.plant_src ... (pendubot/src/__init__.py points that package at the checkout).
SOURCE_ROOT = ROOT if CHECKOUT else PACKAGE_DIR / "src"
SOURCE_PACKAGE = "pendubot.src."
# Where `pendubot build` writes by default: the checkout's fmus/ and cross-check/, else the current folder's.
BUILD_ROOT = ROOT if CHECKOUT else Path(".")
