"""CDR encoding of the project's message types (``replay/log/msg/*.msg``), built from
their definitions.

Every ``stibvs_msgs`` type is flat: a ``std_msgs/Header``, then fields of the primitive
types ``bool``, ``uint32``, ``int64``, ``float64`` and ``string``, or unbounded arrays of
``bool``, ``int64`` and ``float64``. rosbags serialises a message from nested
dataclasses (the header's two), field by field with a check each; :func:`encode`
writes the same bytes from a mapping of the fields: one
precompiled ``struct`` per run of scalar fields, for each alignment the run can start
at (a test compares the bytes with rosbags' on every type).

CDR layout (little endian, ROS 2): a 4-byte encapsulation header; each primitive aligned
to its size counted from the header's end; a string is a uint32 length (with the NUL)
and its bytes; an array a uint32 count, then its elements aligned to their size (no
padding for an empty array).
"""

from __future__ import annotations

import struct
from collections.abc import Mapping
from dataclasses import dataclass
from functools import cache

import numpy as np
from numpy.typing import ArrayLike

from replay.log import schema as s

CDR_LE = b"\x00\x01\x00\x00"
_U32 = struct.Struct("<I")
_HEADER = struct.Struct("<iII")
#: primitive type -> (struct code, size [bytes]) of the scalars
SCALARS = {"bool": ("?", 1), "uint32": ("I", 4), "int64": ("q", 8), "float64": ("d", 8)}
#: element type -> numpy dtype of the arrays
ARRAYS = {"bool": np.dtype(np.bool_), "int64": np.dtype("<i8"), "float64": np.dtype("<f8")}


class FlatCdrError(ValueError):
    """A message definition that is not flat."""


@dataclass(frozen=True)
class Field:
    """One field of a flat message: its name and primitive ``kind``; ``array``: ``kind[]``."""

    name: str
    kind: str
    array: bool


@dataclass(frozen=True)
class _Run:
    """Consecutive scalar fields: their names and one Struct per start alignment (the
    offset from the header's end, mod 8), padding included."""

    names: tuple[str, ...]
    structs: tuple[struct.Struct, ...]


def fields_of(text: str) -> tuple[Field, ...]:
    """The fields after the leading ``std_msgs/Header header`` of a ``.msg`` text (comments
    and blank lines skipped). Raises :class:`FlatCdrError` for a type that is not flat."""
    out: list[Field] = []
    for line in text.splitlines():
        body = line.split("#", 1)[0].split()
        if not body:
            continue
        if len(body) != 2:
            raise FlatCdrError(f"cannot read the field line {line.strip()!r}")
        typ, name = body
        array = typ.endswith("[]")
        kind = typ[:-2] if array else typ
        if not out and name == "header" and kind == "std_msgs/Header" and not array:
            out.append(Field(name, kind, False))
            continue
        known = kind in ARRAYS if array else (kind in SCALARS or kind == "string")
        if not known:
            raise FlatCdrError(f"field {name!r} of type {typ!r} is not flat")
        out.append(Field(name, kind, array))
    if not out or out[0].kind != "std_msgs/Header":
        raise FlatCdrError("a flat message starts with std_msgs/Header header")
    return tuple(out[1:])


def _run(fields: list[Field]) -> _Run:
    structs = []
    for start in range(8):
        fmt, pos = "<", start
        for f in fields:
            code, size = SCALARS[f.kind]
            pad = (-pos) % size
            fmt += "x" * pad + code
            pos += pad + size
        structs.append(struct.Struct(fmt))
    return _Run(tuple(f.name for f in fields), tuple(structs))


@cache
def plan_of(msgtype: str) -> tuple[_Run | Field, ...]:
    """The encoding plan of a project type: runs of scalars, strings and arrays."""
    if msgtype not in s.PROJECT_TYPES:
        raise FlatCdrError(f"{msgtype} is not a stibvs_msgs type")
    text = (s.MSG_DIR / f"{msgtype.rsplit('/', 1)[1]}.msg").read_text("utf-8")
    parts: list[_Run | Field] = []
    pending: list[Field] = []
    for f in fields_of(text):
        if f.array or f.kind == "string":
            if pending:
                parts.append(_run(pending))
                pending = []
            parts.append(f)
        else:
            pending.append(f)
    if pending:
        parts.append(_run(pending))
    return tuple(parts)


def encode(msgtype: str, t_ns: int, frame: str, values: Mapping[str, ArrayLike]) -> bytes:
    """The CDR bytes of a ``msgtype`` message stamped ``t_ns`` [ns] in ``frame``, its fields
    from ``values`` (arrays as any array-like, strings as str): byte for byte what
    rosbags' ``serialize_cdr`` writes."""
    name = frame.encode("utf-8") + b"\x00"
    sec, nsec = divmod(int(t_ns), 1_000_000_000)
    out = bytearray(CDR_LE)
    out += _HEADER.pack(sec, nsec, len(name))
    out += name
    for part in plan_of(msgtype):
        if isinstance(part, _Run):
            out += part.structs[(len(out) - 4) % 8].pack(*[values[n] for n in part.names])
            continue
        out += b"\x00" * ((4 - len(out)) % 4)
        if part.array:
            a = np.ascontiguousarray(values[part.name], dtype=ARRAYS[part.kind]).reshape(-1)
            out += _U32.pack(a.size)
            if a.size:
                out += b"\x00" * ((4 - len(out)) % a.dtype.itemsize)
                out += a.tobytes()
        else:
            raw = str(values[part.name]).encode("utf-8") + b"\x00"
            out += _U32.pack(len(raw))
            out += raw
    return bytes(out)
