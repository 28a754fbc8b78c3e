"""The one validation layer for every TOML file a user writes: scenarios, topic maps,
budgets and platforms (format 1).

Each file kind is a pydantic v2 model, one class per TOML table, derived from
:class:`Table`: strict types (an integer where a number is expected is fine, a string or a
boolean is not), no unknown keys, ranges as field constraints (``Field(gt=..., le=...)``),
choices as ``Literal[...]``, lists as ``tuple[float, ...]`` with a fixed length.
:func:`model_from_dict` (plain data) and :func:`load_model` (a file) validate, and turn
the first fault pydantic reports into
the project's one-line :class:`ConfigError` naming the file, the key, the value and the
reason, e.g.::

    paper.toml: key 'trigger.sigma' = 1.5 is out of range (0, 1)
    paper.toml: missing key 'run.steps'
    paper.toml: unknown key 'mpc.horizn' (allowed: backend, depth, ...)
    paper.toml: key 'mpc.horizon' must be an integer, got str

A check pydantic has no constraint for raises :func:`key_error` in a field validator
(``key '...' = value`` + the reason) or :func:`file_error` in a model validator (the whole
reason, for checks across keys).

Adding a key to a file kind is one line in the class of its table, for example a trigger
key ``eps_hold`` in (0, 1e6]::

    class TriggerConfig(Table):
        ...
        eps_hold: float = Field(gt=0.0, le=1e6)  # [px]

(the scenario files under ``datasets/scenarios/`` then need the key too, since every key
is required unless the field has a default). The error messages need nothing: the range,
the type and the choices come from the annotation. A new table is a new :class:`Table` class
and one field of that type in the file's model.
"""

from __future__ import annotations

import datetime
import json
import math
import tomllib
import types
import typing
from collections.abc import Mapping
from pathlib import Path
from typing import Annotated, TypeAlias, TypeVar

import annotated_types as at
from pydantic import BaseModel, ConfigDict, ValidationError, model_validator
from pydantic_core import ErrorDetails, PydanticCustomError

from replay.errors import ConfigError

FORMAT = 1

M = TypeVar("M", bound=BaseModel)
C = TypeVar("C")

#: a value of a TOML file, as ``tomllib`` returns it
TomlValue: TypeAlias = (
    str | int | float | bool | datetime.datetime | datetime.date | datetime.time
    | list["TomlValue"] | dict[str, "TomlValue"])
TomlTable: TypeAlias = dict[str, TomlValue]
#: changes to a file's tables: table -> key -> value (as the file would set it)
Overrides: TypeAlias = dict[str, dict[str, TomlValue]]

# custom error types: a fault of one key, or a fault across keys (the whole message)
_KEY_ERROR = "stibvs_key"
_FILE_ERROR = "stibvs_file"


class Table(BaseModel):
    """One TOML table (or a whole flat file): strict, frozen, no unknown keys, finite
    numbers; a TOML list is read as a tuple (declare list keys as ``tuple[float, ...]``
    with ``min_length``/``max_length``)."""

    model_config = ConfigDict(strict=True, extra="forbid", frozen=True, allow_inf_nan=False)

    @model_validator(mode="before")
    @classmethod
    def _lists_as_tuples(cls, data: object) -> object:
        if isinstance(data, Mapping):
            return {k: tuple(v) if isinstance(v, list) else v for k, v in data.items()}
        return data


def key_error(reason: str) -> PydanticCustomError:
    """The error a field validator raises: the message is ``key 'K' = V`` + ``reason``."""
    return PydanticCustomError(_KEY_ERROR, "{reason}", {"reason": reason})


def file_error(message: str) -> PydanticCustomError:
    """The error a model validator raises: ``FILE: `` + ``message`` (say which keys)."""
    return PydanticCustomError(_FILE_ERROR, "{message}", {"message": message})


def model_from_dict(d: object, model: type[M], where: str, fmt: int | None = FORMAT) -> M:
    """Validate plain data (as parsed from TOML; anything else is refused) into ``model``;
    the first fault is a
    one-line :class:`ConfigError` naming ``where``, the key, the value and the reason.

    ``fmt``: the ``format`` key the file must carry (``None``: no such key).
    """
    if not isinstance(d, Mapping):
        raise ConfigError(f"{where}: must be a table of keys, got {type(d).__name__}")
    data = dict(d)
    if fmt is not None:
        check_format(data.pop("format", _MISSING), fmt, where)
    try:
        return model.model_validate(data)
    except ValidationError as err:
        raise ConfigError(describe(err, model, where, fmt is not None)) from err


def load_model(path: str | Path, model: type[M], fmt: int | None = FORMAT) -> M:
    """Read a TOML file and validate it into ``model`` (see :func:`model_from_dict`)."""
    return model_from_dict(read_toml(path), model, str(path), fmt)


class _Missing:
    pass


_MISSING = _Missing()


def check_format(value: object, fmt: int, where: str) -> None:
    """The ``format`` key: present and equal to ``fmt``."""
    if value is _MISSING:
        raise ConfigError(f"{where}: missing key 'format' (expected {fmt})")
    if isinstance(value, bool) or value != fmt:
        raise ConfigError(f"{where}: key 'format' = {value!r}, only format {fmt} is known")


def read_toml(path: str | Path) -> TomlTable:
    """Read a TOML file (scenario, topic map, budget, platform); a missing, unreadable or
    invalid file is a one-line :class:`ConfigError` naming it."""
    p = Path(path)
    try:
        text = p.read_bytes().decode("utf-8")
    except FileNotFoundError as err:
        raise ConfigError(f"{p}: no such file") from err
    except (OSError, UnicodeDecodeError) as err:
        raise ConfigError(f"{p}: cannot read: {err}") from err
    return parse_toml(text, str(p))


def parse_toml(text: str, where: str) -> TomlTable:
    """TOML text to data; a syntax error is a :class:`ConfigError` naming ``where``."""
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"{where}: not valid TOML: {err}") from err


def dump_toml(d: Mapping[str, TomlValue]) -> str:
    """A minimal TOML writer for scenario-shaped data (tables of scalars and lists)."""
    lines: list[str] = []
    for k, v in d.items():
        if not isinstance(v, Mapping):
            lines.append(f"{k} = {_toml_value(v)}")
    for k, v in d.items():
        if isinstance(v, Mapping):
            lines.append(f"\n[{k}]")
            lines.extend(f"{kk} = {_toml_value(vv)}" for kk, vv in v.items())
    return "\n".join(lines) + "\n"


def _toml_value(v: TomlValue) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int | float):
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {type(v).__name__} as TOML")


# ---------------------------------------------------------------- pydantic error -> one line

_TYPE_NAMES = {
    "int_type": "an integer", "int_from_float": "an integer", "int_parsing": "an integer",
    "float_type": "a number", "float_parsing": "a number",
    "string_type": "a string", "bool_type": "a boolean",
}
_RANGE = {"greater_than", "greater_than_equal", "less_than", "less_than_equal",
          "finite_number"}
_LENGTH = {"too_short", "too_long", "tuple_type", "list_type"}


def describe(err: ValidationError, model: type[BaseModel], where: str,
             has_format: bool = True) -> str:
    """The first fault of ``err`` as one line: ``where: key 'a.b' = value reason``."""
    e: ErrorDetails = err.errors(include_url=False)[0]
    loc = tuple(e["loc"])
    kind, value = e["type"], e.get("input")
    ctx = e.get("ctx") or {}
    key = ".".join(str(x) if isinstance(x, str) else f"[{x}]" for x in loc).replace(".[", "[")
    ann = _annotation(model, loc)
    if kind == _FILE_ERROR:
        return f"{where}: {ctx['message']}"
    if kind == _KEY_ERROR:
        return f"{where}: key '{key}' = {value!r} {ctx['reason']}"
    if kind == "missing":
        bare = _bare(ann)
        if isinstance(bare, type) and issubclass(bare, BaseModel):
            return f"{where}: missing table [{key}]"
        return f"{where}: missing key '{key}'"
    if kind == "extra_forbidden":
        parent = _annotation(model, loc[:-1]) if loc[:-1] else model
        allowed = sorted(_fields(parent) | ({"format"} if has_format and not loc[:-1] else set()))
        return f"{where}: unknown key '{key}' (allowed: {', '.join(allowed)})"
    if kind in ("model_type", "model_attributes_type", "dict_type"):
        return f"{where}: key '{key}' must be a table, got {type(value).__name__}"
    if kind in _TYPE_NAMES:
        return f"{where}: key '{key}' must be {_TYPE_NAMES[kind]}, got {type(value).__name__}"
    if kind in _RANGE:
        return f"{where}: key '{key}' = {value!r} is out of range {_range(ann)}"
    if kind in _LENGTH:
        n = _constraint(ann, at.MinLen)
        return f"{where}: key '{key}' must be a list of {n.min_length if n else ''} numbers"
    if kind == "literal_error" and not isinstance(value, str):
        return f"{where}: key '{key}' must be a string, got {type(value).__name__}"
    if kind == "literal_error":
        names = ", ".join(str(c) for c in typing.get_args(_bare(ann)))
        return f"{where}: key '{key}' = {value!r} is not one of {names}"
    if kind == "string_too_short":
        return f"{where}: key '{key}' must not be empty"
    return f"{where}: key '{key}' = {value!r}: {e['msg']}"


# Annotations are type forms (classes, ``Annotated[...]``, unions, ``Literal[...]``): typed
# ``object`` here, they are only inspected with isinstance and typing.get_origin/get_args.


def _bare(ann: object) -> object:
    """The type inside ``Annotated[...]``; of an optional ``X | None``, ``X``."""
    while typing.get_origin(ann) is Annotated:
        ann = typing.get_args(ann)[0]
    if typing.get_origin(ann) in (typing.Union, types.UnionType):
        rest = [a for a in typing.get_args(ann) if a is not type(None)]
        if len(rest) == 1:
            return _bare(rest[0])
    return ann


def _metadata(ann: object) -> list[object]:
    out: list[object] = []
    while typing.get_origin(ann) is Annotated:
        args = typing.get_args(ann)
        out.extend(args[1:])
        ann = args[0]
    for m in list(out):  # pydantic's FieldInfo carries the annotated_types constraints
        out.extend(getattr(m, "metadata", []))
    return out


def _annotation(model: type[BaseModel], loc: tuple[int | str, ...]) -> object:
    """The annotation (with its constraints) of the value at ``loc`` in ``model``."""
    ann: object = model
    for part in loc:
        bare = _bare(ann)
        if isinstance(part, str) and isinstance(bare, type) and issubclass(bare, BaseModel):
            f = bare.model_fields.get(part)
            if f is None:
                return None
            ann = Annotated[f.annotation, *f.metadata] if f.metadata else f.annotation
        elif isinstance(part, int) and typing.get_origin(bare) is tuple:
            ann = typing.get_args(bare)[0]
        else:
            return None
    return ann


def _fields(ann: object) -> set[str]:
    bare = _bare(ann)
    if isinstance(bare, type) and issubclass(bare, BaseModel):
        return set(bare.model_fields)
    return set()


def _constraint(ann: object, kind: type[C]) -> C | None:
    return next((m for m in _metadata(ann) if isinstance(m, kind)), None)


def _range(ann: object) -> str:
    """``(lo, hi]`` and friends from the constraints of ``ann``."""
    lo = next((m for m in _metadata(ann) if isinstance(m, at.Gt | at.Ge)), None)
    hi = next((m for m in _metadata(ann) if isinstance(m, at.Lt | at.Le)), None)
    lo_s = f"({lo.gt:g}" if isinstance(lo, at.Gt) else f"[{lo.ge:g}" if lo else f"[{-math.inf}"
    hi_s = f"{hi.lt:g})" if isinstance(hi, at.Lt) else f"{hi.le:g}]" if hi else f"{math.inf}]"
    return f"{lo_s}, {hi_s}"


__all__ = [
    "FORMAT", "Overrides", "Table", "TomlTable", "TomlValue", "check_format", "describe",
    "dump_toml", "file_error", "key_error", "load_model", "model_from_dict", "parse_toml",
    "read_toml",
]
