"""Files written so that a crash or a full disk never leaves a half-written result: write beside the target, then
rename. Also the checks made before a run writes anything, and strict JSON."""
import errno
import json
import math
import os
from contextlib import contextmanager
from pathlib import Path

from pendubot.errors import EnvironmentFault, UsageError, environment_fault


@contextmanager
def replacing(path):
    """Yield a temporary path (`<path>.tmp`) to write; on success it replaces path, on failure it is removed."""
    tmp = Path(f"{path}.tmp")
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def strict(obj):
    """obj with every non-finite float replaced by None, so json.dumps writes null (JSON has no NaN)."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: strict(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [strict(v) for v in obj]
    return obj


def write_json(path, obj):
    """obj as strict JSON (NaN and infinities as null), indented, keys sorted, written atomically."""
    text = json.dumps(strict(obj), indent=2, sort_keys=True, allow_nan=False) + "\n"
    with replacing(path) as tmp:
        tmp.write_text(text)


def file_to_write(path, what, example, other):
    """Path of a file about to be written (`what`, e.g. "PNG"): not a folder, in a folder that can be written
    (created if needed; writable_folder). example: a file name to suggest; other: how the caller names the path."""
    path = Path(path)
    if path.is_dir():
        raise UsageError(f"{path} is a folder; name the {what} to write, e.g. {path / example}")
    writable_folder(path.parent, f"the {what}'s folder", other)
    return path


def writable_folder(path, what="the output folder", other="folder"):
    """Create folder path (and its parents) if needed and check that files can be written in it; a file in the
    way, a missing permission or a read-only disk raises a PendubotError naming `what` and the fix (give another
    `other`: how the caller names the folder, e.g. --out). Returns it."""
    path = Path(path)
    for parent in [path, *path.parents]:
        if parent.exists() and not parent.is_dir():
            where = f"{path} is" if parent == path else f"{path}: {parent} is"
            fault = EnvironmentFault(f"{what} {where} a file, not a folder; remove it or give another {other}")
            fault.errno = errno.ENOTDIR
            raise fault
    try:
        path.mkdir(parents=True, exist_ok=True)
        probe = path / f".pendubot-probe-{os.getpid()}"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        raise environment_fault(exc, f"{what} {path} cannot be written (give another {other})") from None
    return path
