"""Files written whole and the room a checkpoint takes on disk.

:func:`write_atomic` writes through a temporary file beside the target, synced and renamed,
so the file is complete or absent. :func:`space_short` warns before a save that the file
system of the checkpoints has less room than the newest step took.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path


def write_atomic(path: str | Path, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file in the same folder, synced and
    renamed, so ``path`` is complete or absent."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def disk_bytes(path: str | Path) -> int:
    """Bytes a folder takes on disk (allocated blocks where the OS reports them)."""
    total = 0
    for root, _, files in os.walk(path):
        for f in files:
            st = os.lstat(os.path.join(root, f))
            total += st.st_blocks * 512 if hasattr(st, "st_blocks") else st.st_size
    return total


def space_short(mngr) -> tuple[int, int, int] | None:
    """(free bytes, bytes of the newest complete step, that step) when the file system of the
    checkpoints has less room than that step takes, so the next save would likely fail;
    None when there is room or no step yet."""
    step = mngr.latest_step()
    if step is None:
        return None
    d = Path(mngr.directory)
    need = disk_bytes(d / str(step))
    free = shutil.disk_usage(d).free
    return (free, need, step) if free < need else None
