"""The report's per-log cache: a rebuilt report does not analyse a log again.

Each finished per-log task (:class:`verify.report.model.LogAnalysis`, its figures and
thumbnails included) is kept in ``<report>/.cache/<key>.npz``. The key is a digest of
the log's content (BLAKE2b of its bytes: a log rewritten in place, or another log at the
same path, misses), its tag in the report (figure titles and file names carry it), the
energy platform file's content, and the source of the ``replay`` and ``verify`` packages
(a code change misses every entry). Copies of one log under other names are separate
logs of the report (another tag) and are analysed each.

An entry holds data only, since a report folder may come from elsewhere (a CI artifact, a
shared drive): an ``.npz`` (read with ``allow_pickle=False``) of numeric arrays (the
analysis' arrays, its files' bytes as ``uint8``) and ``entry``, the analysis as JSON in
which every value that JSON has no type for is tagged (:func:`encode`): an array or bytes
by its index, a path, a tuple, a mapping with keys other than strings, and the three
dataclasses of an analysis by name (:data:`TYPES`, built by their constructors). Nothing
in an entry is imported, called or unpickled; an entry that does not decode is analysed
again.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import os
import zipfile
from importlib.resources import files
from pathlib import Path
from typing import Any

import numpy as np

from verify.analysis.compare import CompareRow
from verify.report.model import LogAnalysis, ReportFigure

CACHE_DIR = ".cache"
FORMAT = 2  # of the cached entries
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
        root = Path(str(files(pkg)))
        for p in sorted(root.rglob("*.py")):
            h.update(f"{pkg}/{p.relative_to(root).as_posix()}".encode())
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
        """The cached analysis, or None (missing, or not a valid entry: then analysed
        again)."""
        path = self.dir / f"{key}.npz"
        if not path.is_file():
            return None
        try:
            with np.load(path, allow_pickle=False) as z:
                arrays = {name: z[name] for name in z.files}
            got = decode(json.loads(arrays.pop("entry").tobytes()), arrays)
        except (OSError, EOFError, ValueError, KeyError, TypeError, IndexError,
                zipfile.BadZipFile):
            return None
        return got if isinstance(got, LogAnalysis) else None

    def put(self, key: str, a: LogAnalysis) -> None:
        """Keep ``a`` (its files included) under ``key``; written to a temporary file and
        renamed."""
        self.dir.mkdir(parents=True, exist_ok=True)
        arrays: list[np.ndarray] = []
        entry = json.dumps(encode(a, arrays)).encode()
        tmp = self.dir / f"{key}.npz.tmp"
        named: dict[str, Any] = {f"a{i}": x for i, x in enumerate(arrays)}
        with open(tmp, "wb") as f:
            np.savez(f, entry=np.frombuffer(entry, dtype=np.uint8), **named)
        os.replace(tmp, self.dir / f"{key}.npz")


#: the dataclasses an entry may hold, by name
TYPES: dict[str, type[Any]] = {t.__name__: t for t in (LogAnalysis, ReportFigure, CompareRow)}


def encode(x: object, arrays: list[np.ndarray]) -> Any:
    """``x`` as JSON data (module docstring); its arrays and bytes are appended to
    ``arrays`` and referred to by index. Anything else is a TypeError."""
    if x is None or isinstance(x, bool | int | float | str):
        return x
    if isinstance(x, np.generic):
        return encode(x.item(), arrays)
    if isinstance(x, np.ndarray | bytes):
        arr = x if isinstance(x, np.ndarray) else np.frombuffer(x, dtype=np.uint8)
        if arr.dtype.hasobject:
            raise TypeError("cannot cache an array of objects")
        arrays.append(arr)
        return {"ndarray" if isinstance(x, np.ndarray) else "bytes": len(arrays) - 1}
    if isinstance(x, Path):
        return {"path": str(x)}
    if isinstance(x, list):
        return [encode(v, arrays) for v in x]
    if isinstance(x, tuple):
        return {"tuple": [encode(v, arrays) for v in x]}
    if isinstance(x, dict):
        if all(isinstance(k, str) for k in x):
            return {"dict": {k: encode(v, arrays) for k, v in x.items()}}
        return {"items": [[encode(k, arrays), encode(v, arrays)] for k, v in x.items()]}
    name = type(x).__name__
    if dataclasses.is_dataclass(x) and TYPES.get(name) is type(x):
        return {"dataclass": name, "fields": {f.name: encode(getattr(x, f.name), arrays)
                                             for f in dataclasses.fields(x)}}
    raise TypeError(f"cannot cache a {name}")


def decode(x: Any, arrays: dict[str, np.ndarray]) -> Any:
    """The value :func:`encode` wrote (``arrays``: the entry's ``a<i>`` arrays); anything
    else is a ValueError, KeyError or TypeError."""
    if x is None or isinstance(x, bool | int | float | str):
        return x
    if isinstance(x, list):
        return [decode(v, arrays) for v in x]
    if not isinstance(x, dict) or len(x) != (2 if "dataclass" in x else 1):
        raise ValueError("not a cache entry value")
    tag, v = next(iter(x.items()))
    if tag in ("ndarray", "bytes"):
        arr = arrays[f"a{_index(v)}"]
        return arr if tag == "ndarray" else arr.tobytes()
    if tag == "path" and isinstance(v, str):
        return Path(v)
    if tag == "tuple" and isinstance(v, list):
        return tuple(decode(e, arrays) for e in v)
    if tag == "dict" and isinstance(v, dict):
        return {str(k): decode(e, arrays) for k, e in v.items()}
    if tag == "items" and isinstance(v, list):
        return {decode(k, arrays): decode(e, arrays) for k, e in v}
    if tag == "dataclass" and isinstance(x.get("fields"), dict):
        cls = TYPES[str(v)]
        names = {f.name for f in dataclasses.fields(cls)}
        if not set(x["fields"]) <= names:
            raise ValueError(f"fields of no {cls.__name__}")
        return cls(**{k: decode(e, arrays) for k, e in x["fields"].items()})
    raise ValueError(f"not a cache entry value: {tag!r}")


def _index(v: object) -> int:
    if not isinstance(v, int) or isinstance(v, bool):
        raise TypeError(f"{v!r} is not an array index")
    return v
