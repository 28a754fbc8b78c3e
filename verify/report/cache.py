"""The report's per-log cache: a rebuilt report does not analyse a log again.

Each finished per-log task (:class:`verify.report.model.LogAnalysis`, its figures and
thumbnails included) is kept in ``<report>/.cache/<key>.pickle``. The key is a digest of
the log's content (BLAKE2b of its bytes: a log rewritten in place, or another log at the
same path, misses), its tag in the report (figure titles and file names carry it), the
energy platform file's content, and the source of the ``replay`` and ``verify`` packages
(a code change misses every entry). Copies of one log under other names are separate
logs of the report (another tag) and are analysed each. The pickles are the report's
own: only files this module wrote under that key are read back.
"""

from __future__ import annotations

import functools
import hashlib
import os
import pickle
from pathlib import Path

from verify.report.model import LogAnalysis

ROOT = Path(__file__).resolve().parents[2]
CACHE_DIR = ".cache"
FORMAT = 1  # of the cached entries
CHUNK = 1 << 20  # bytes read at a time when hashing [B]


def file_digest(path: str | Path) -> str:
    """BLAKE2b-128 of the file's bytes, hex."""
    h = hashlib.blake2b(digest_size=16)
    with open(path, "rb") as f:
        while block := f.read(CHUNK):
            h.update(block)
    return h.hexdigest()


@functools.lru_cache(maxsize=1)
def code_digest() -> str:
    """BLAKE2b-128 of every ``.py`` file of the ``replay`` and ``verify`` packages (path and
    content, sorted), hex."""
    h = hashlib.blake2b(digest_size=16)
    for pkg in ("replay", "verify"):
        for p in sorted((ROOT / pkg).rglob("*.py")):
            h.update(p.relative_to(ROOT).as_posix().encode())
            h.update(p.read_bytes())
    return h.hexdigest()


class ReportCache:
    """The cache of one report folder (module docstring)."""

    def __init__(self, out_dir: Path, platform: str | None) -> None:
        self.dir = Path(out_dir) / CACHE_DIR
        plat = file_digest(platform) if platform else ""
        self._salt = f"{FORMAT}|{code_digest()}|{plat}"

    def key(self, log: str | Path, tag: str) -> str:
        """The entry's key of ``log`` under ``tag``."""
        text = f"{self._salt}|{tag}|{file_digest(log)}"
        return hashlib.blake2b(text.encode(), digest_size=16).hexdigest()

    def get(self, key: str) -> LogAnalysis | None:
        """The cached analysis, or None (missing, or unreadable: then analysed again)."""
        path = self.dir / f"{key}.pickle"
        if not path.is_file():
            return None
        try:
            with open(path, "rb") as f:
                got: LogAnalysis = pickle.load(f)
        except (OSError, pickle.UnpicklingError, EOFError, AttributeError, ImportError):
            return None
        return got

    def put(self, key: str, a: LogAnalysis) -> None:
        """Keep ``a`` (its files included) under ``key``; written to a temporary file and
        renamed."""
        self.dir.mkdir(parents=True, exist_ok=True)
        tmp = self.dir / f"{key}.pickle.tmp"
        with open(tmp, "wb") as f:
            pickle.dump(a, f, protocol=pickle.HIGHEST_PROTOCOL)
        os.replace(tmp, self.dir / f"{key}.pickle")
