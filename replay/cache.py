"""The user's cache directory of derived files (compiled kernels, parsed message types).

Everything in it is derived from sources that name it (a file's name carries the digest of
what it was made from), so deleting the directory loses nothing but time.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path


def cache_dir() -> Path:
    """``$STIBVS_CACHE_DIR``, else ``$XDG_CACHE_HOME/stibvs``, else ``~/.cache/stibvs``."""
    env = os.environ.get("STIBVS_CACHE_DIR")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME")
    return (Path(base) if base else Path.home() / ".cache") / "stibvs"


def write_atomic(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file in the same directory and a
    rename, so a concurrent reader sees the old file, the new one, or none."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
