"""The built-in data files: scenarios, platform profiles, budgets and xi models.

They are package data (``replay/builtin``, which is the repository's ``datasets/`` folder),
read through :mod:`importlib.resources`, so an installed wheel finds them as a checkout
does. Every command that takes one of these files takes either a path or a built-in name
(``paper``, ``laptop``, ``ci``): :func:`resolve` is the one place that turns a name into a
file.
"""

from __future__ import annotations

from importlib.resources import files
from pathlib import Path
from typing import Literal

from replay.errors import ConfigError

Kind = Literal["scenarios", "platforms", "budgets", "xi-models"]
KINDS: tuple[Kind, ...] = ("scenarios", "platforms", "budgets", "xi-models")

DEFAULT_PLATFORM = "laptop"
"""The platform of every energy figure unless one is named: the machine that wrote the
logs (``cpu_scale`` 1)."""


def builtin_dir(kind: Kind) -> Path:
    """The folder of the built-in files of ``kind``."""
    if kind not in KINDS:
        raise ValueError(f"unknown kind of built-in file {kind!r}; one of {', '.join(KINDS)}")
    return Path(str(files("replay") / "builtin" / kind))


def names(kind: Kind) -> list[str]:
    """The built-in names of ``kind``, sorted (file names without ``.toml``)."""
    d = builtin_dir(kind)
    return sorted(p.stem for p in d.glob("*.toml")) if d.is_dir() else []


def builtin(kind: Kind, name: str) -> Path:
    """The built-in file ``name`` (with or without ``.toml``) of ``kind``; a
    :class:`ConfigError` listing the names there are when there is none."""
    stem = name.removesuffix(".toml")
    path = builtin_dir(kind) / f"{stem}.toml"
    if "/" in stem or not path.is_file():
        known = ", ".join(names(kind)) or "none"
        raise ConfigError(f"{name}: no such file, and no built-in {kind[:-1]} of that name "
                          f"(built-in: {known})")
    return path


def resolve(kind: Kind, name_or_path: str | Path) -> Path:
    """``name_or_path`` as a file: an existing path as it is, else the built-in file of that
    name. A path that names a folder or a missing file with a folder part is returned as it
    is, so that the reader reports the fault on the path the user gave."""
    p = Path(name_or_path)
    if p.exists() or len(p.parts) > 1:
        return p
    return builtin(kind, str(name_or_path))


def default_platform() -> Path:
    """The file of :data:`DEFAULT_PLATFORM`."""
    return builtin("platforms", DEFAULT_PLATFORM)
