"""The shipped scenarios and sweeps by the names `pendubot list` prints and by short names, in the checkout and
installed (where they are pendubot/data/scenarios/). load_scenario, load_sweep, and through load_scenario the SSP
export and `pendubot run`, read every path through `resolve`:

    scenarios/lqg.toml, lqg.toml, lqg                          -> the shipped scenarios/lqg.toml
    scenarios/sweeps/swing_up.toml, sweeps/swing_up, swing_up  -> the shipped scenarios/sweeps/swing_up.toml
                                                                  (the last only where a sweep is read)

A path that names a file (absolute, or relative to the current folder) is that file: a file in the current folder
wins over the shipped one of the same name. A name that is neither is returned as it is, for the reader's message
that it does not exist.
"""
from pathlib import Path

from pendubot import SCENARIO_DIR

SCENARIO, SWEEP = "scenario", "sweep"
LIST_HEADER = ("# the shipped scenarios and sweeps: run one by the name shown or its short name (`pendubot run lqg`, "
               "`pendubot sweep noise_lqr_vs_lqg`); a file of that name in the current folder is used instead")


def resolve(path, kind=SCENARIO):
    """The file a scenario's or sweep's name stands for.

    Parameters
    ----------
    path : str or pathlib.Path
        A file, or a shipped file's name as `pendubot list` prints it or a short one ("lqg", "lqg.toml").
    kind : str
        SCENARIO or SWEEP: which shipped files to look among.

    Returns
    -------
    pathlib.Path
        path itself if it is a file (or absolute), else the shipped file of that name, else Path(path) unchanged.
    """
    path = Path(path)
    if path.is_file() or path.is_absolute():
        return path
    for candidate in candidates(path, kind):
        if candidate.is_file():
            return candidate
    return path


def candidates(path, kind=SCENARIO):
    """Where a shipped file of that name would be, in the order tried."""
    parts = Path(path).parts
    if parts[:1] == ("scenarios",):   # the name `pendubot list` prints
        parts = parts[1:]
    if not parts or ".." in parts:
        return []
    name = Path(*parts)
    if name.suffix != ".toml":
        name = name.with_name(name.name + ".toml")
    folders = [SCENARIO_DIR / "sweeps", SCENARIO_DIR] if kind == SWEEP else [SCENARIO_DIR]
    return [folder / name for folder in folders]


def shipped():
    """(the name `pendubot list` prints, path) of every shipped scenario, then every shipped sweep."""
    paths = sorted(SCENARIO_DIR.glob("*.toml")) + sorted(SCENARIO_DIR.glob("sweeps/*.toml"))
    return [(Path("scenarios", p.relative_to(SCENARIO_DIR)).as_posix(), p) for p in paths]
