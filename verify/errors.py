"""The verify package's exception type, and the loader of budget and platform files.

Every such file is named by a path or a built-in name (:func:`resolved`, through
:func:`replay.resources.resolve`).

Both files are flat TOML tables, format 1, validated by the one validation layer of every
file a user writes (:mod:`replay.config.validate`): an unknown or missing key, a wrong type
or an out-of-range value is a one-line :class:`VerifyError` naming the file, the key, the
value and what is allowed (the :class:`ConfigError` it wraps is its ``__cause__``).
"""

from __future__ import annotations

from pathlib import Path
from typing import TypeVar

from pydantic import BaseModel

from replay.config.validate import load_model, model_from_dict
from replay.errors import ConfigError, StibvsError
from replay.resources import Kind, resolve

M = TypeVar("M", bound=BaseModel)


class VerifyError(StibvsError):
    """A budget or platform file that does not validate, or input the gate cannot use."""


def file_from_dict(d: object, model: type[M], where: str) -> M:
    """Validate plain data into ``model`` (:func:`replay.config.validate.model_from_dict`);
    a fault is a :class:`VerifyError`."""
    try:
        return model_from_dict(d, model, where)
    except ConfigError as err:
        raise VerifyError(str(err)) from err


def resolved(kind: Kind, name_or_path: str | Path) -> Path:
    """``name_or_path`` as a file: a path as it is, else the built-in file of ``kind`` of
    that name (:func:`replay.resources.resolve`); an unknown name is a :class:`VerifyError`
    listing the built-in names."""
    try:
        return resolve(kind, name_or_path)
    except ConfigError as err:
        raise VerifyError(str(err)) from err


def load_file(path: str | Path, model: type[M]) -> M:
    """Read and validate a file into ``model``; a missing, unreadable, invalid or
    non-validating file is a :class:`VerifyError`."""
    try:
        return load_model(path, model)
    except ConfigError as err:
        raise VerifyError(str(err)) from err
