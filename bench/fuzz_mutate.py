"""The mutations of ``make fuzz``: each takes a file's bytes and a seeded generator and
returns the mutated bytes and the byte spans of the original it touched.

Record boundaries for ``swap`` come from the container's own framing (MCAP: opcode and
length, after the 8-byte magic; ROS 1: header length, header, data length, data, after
the 13-byte version line; SQLite: pages of the header's page size), walked here without
the readers under test.
"""

from __future__ import annotations

import struct
from collections.abc import Callable

import numpy as np

Span = tuple[int, int]  # [start, end) of the original bytes [B]
Mutation = tuple[bytes, tuple[Span, ...]]

MCAP_MAGIC = b"\x89MCAP0\r\n"
ROS1_MAGIC = b"#ROSBAG V2.0\n"
SQLITE_MAGIC = b"SQLite format 3\x00"
EDGE = 512  # the header and footer mutations stay within this many bytes of the ends [B]


def records(data: bytes) -> list[Span]:
    """The top-level records of an MCAP file, a ROS 1 bag, or the pages of an SQLite
    file; fixed 4 KiB blocks for anything else (a walk stops where the framing breaks)."""
    if data.startswith(MCAP_MAGIC):
        return _walk(data, len(MCAP_MAGIC), lambda i: 9 + _u64(data, i + 1))
    if data.startswith(ROS1_MAGIC):
        def ros1(i: int) -> int:
            hl = _u32(data, i)
            return 8 + hl + _u32(data, i + 4 + hl)

        return _walk(data, len(ROS1_MAGIC), ros1)
    size = 4096
    if data.startswith(SQLITE_MAGIC):
        raw = int.from_bytes(data[16:18], "big")
        size = 65536 if raw == 1 else max(raw, 512)
    return [(a, min(a + size, len(data))) for a in range(0, len(data), size)]


def _u32(data: bytes, i: int) -> int:
    return int(struct.unpack_from("<I", data, i)[0]) if i + 4 <= len(data) else 1 << 62


def _u64(data: bytes, i: int) -> int:
    return int(struct.unpack_from("<Q", data, i)[0]) if i + 8 <= len(data) else 1 << 62


def _walk(data: bytes, start: int, length: Callable[[int], int]) -> list[Span]:
    out, i = [], start
    while i < len(data):
        n = length(i)
        if n <= 0 or i + n > len(data):
            break
        out.append((i, i + n))
        i += n
    return out


def _pos(rng: np.random.Generator, lo: int, hi: int) -> int:
    """A position in [lo, hi) (lo when the range is empty)."""
    return int(rng.integers(lo, hi)) if hi > lo else lo


def bitflip(data: bytes, rng: np.random.Generator) -> Mutation:
    """One to eight single-bit flips anywhere."""
    out = bytearray(data)
    spans = []
    for _ in range(int(rng.integers(1, 9))):
        i = _pos(rng, 0, len(out))
        out[i] ^= 1 << int(rng.integers(0, 8))
        spans.append((i, i + 1))
    return bytes(out), tuple(spans)


def truncate(data: bytes, rng: np.random.Generator) -> Mutation:
    """Cut at a random length (the empty file included)."""
    n = _pos(rng, 0, len(data))
    return data[:n], ((n, len(data)),)


def zeros(data: bytes, rng: np.random.Generator) -> Mutation:
    """A run of 1 B to 4 KiB set to zero."""
    a = _pos(rng, 0, len(data))
    b = min(len(data), a + int(rng.integers(1, 4097)))
    return data[:a] + bytes(b - a) + data[b:], ((a, b),)


def duplicate(data: bytes, rng: np.random.Generator) -> Mutation:
    """A run of 1 B to 1 KiB repeated in place."""
    a = _pos(rng, 0, len(data))
    b = min(len(data), a + int(rng.integers(1, 1025)))
    return data[:b] + data[a:b] + data[b:], ((b, b + 1),)


def insert(data: bytes, rng: np.random.Generator) -> Mutation:
    """1 to 64 random bytes inserted."""
    a = _pos(rng, 0, len(data) + 1)
    extra = rng.integers(0, 256, int(rng.integers(1, 65)), dtype=np.uint8).tobytes()
    return data[:a] + extra + data[a:], ((a, a + 1),)


def _edge(data: bytes, rng: np.random.Generator, lo: int, hi: int) -> Mutation:
    out = bytearray(data)
    spans = []
    for _ in range(int(rng.integers(1, 9))):
        i = _pos(rng, lo, hi)
        if i < len(out):
            out[i] = int(rng.integers(0, 256))
            spans.append((i, i + 1))
    return bytes(out), tuple(spans)


def header(data: bytes, rng: np.random.Generator) -> Mutation:
    """One to eight bytes of the first 512 set to random values."""
    return _edge(data, rng, 0, min(EDGE, len(data)))


def footer(data: bytes, rng: np.random.Generator) -> Mutation:
    """One to eight bytes of the last 512 set to random values."""
    return _edge(data, rng, max(0, len(data) - EDGE), len(data))


def swap(data: bytes, rng: np.random.Generator) -> Mutation:
    """Two records (:func:`records`) exchanged; the file stays as long."""
    recs = records(data)
    if len(recs) < 2:
        return bitflip(data, rng)
    i, j = sorted(int(x) for x in rng.choice(len(recs), 2, replace=False))
    (a0, a1), (b0, b1) = recs[i], recs[j]
    out = data[:a0] + data[b0:b1] + data[a1:b0] + data[a0:a1] + data[b1:]
    return out, ((a0, a1), (b0, b1))


OPS: dict[str, Callable[[bytes, np.random.Generator], Mutation]] = {
    "bitflip": bitflip, "truncate": truncate, "zeros": zeros, "duplicate": duplicate,
    "insert": insert, "header": header, "footer": footer, "swap": swap,
}

