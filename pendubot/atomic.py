"""Atomic file replacement: write beside the target, then rename, so a crash mid-write leaves the old file."""
import os
from contextlib import contextmanager
from pathlib import Path


@contextmanager
def replacing(path):
    """Yield a temporary path (`<path>.tmp`) to write; on success it replaces path, on failure it is removed."""
    tmp = Path(f"{path}.tmp")
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
