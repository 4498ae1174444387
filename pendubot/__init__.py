"""Pendubot LQG co-simulation component set: FMU build, offline design, FMU test harness, scenario runner."""
from pathlib import Path

__version__ = "0.1.0"

ROOT = Path(__file__).resolve().parent.parent
FMU_DIR = ROOT / "fmus"
