"""Pendubot LQG co-simulation component set: FMU build, offline design, FMU test harness, scenario runner."""
from pathlib import Path

__version__ = "0.1.0"

PACKAGE_DIR = Path(__file__).resolve().parent
ROOT = PACKAGE_DIR.parent  # the checkout: the FMUs' sources (plant_src/, controller_src/, native/) are there
# The FMUs and the shipped scenarios: the checkout's top-level folders, or the copies an installed package
# carries (pyproject.toml maps fmus/ and scenarios/ to pendubot/data/), so `pip install .` works from any folder.
DATA_ROOT = ROOT if (ROOT / "pyproject.toml").is_file() else PACKAGE_DIR / "data"
FMU_DIR = DATA_ROOT / "fmus"
SCENARIO_DIR = DATA_ROOT / "scenarios"
