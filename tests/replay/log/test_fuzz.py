"""Fuzz: random cuts and byte flips of a real small log give a LogError (one line, naming
the file) or a clean read of exactly what was written: every step read is the written
step (record field by field, frame pixel by pixel), the steps are a prefix of the run, and
an intact file reads whole. The mutations of ``make fuzz`` (:mod:`bench.fuzz_mutate`:
zeroed runs, repeated and inserted bytes, swapped records too) give a LogError or steps
that are each a written step (a swapped or repeated chunk reorders or repeats them)."""

from __future__ import annotations

from functools import cache
from pathlib import Path
from tempfile import TemporaryDirectory
from typing import Any

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from bench.fuzz_mutate import OPS
from replay.errors import LogError
from replay.log import decode_image, open_log

from .conftest import make_history, same, write_log  # type: ignore[import-not-found]

STEPS = 6


@cache
def _history() -> list[tuple[Any, Any]]:
    return make_history(STEPS)  # type: ignore[no-any-return]


@cache
def _log_bytes() -> bytes:
    with TemporaryDirectory() as d:
        p = write_log(Path(d) / "small.mcap", _history(), chunk_size=8 * 1024)
        data: bytes = p.read_bytes()
        return data


def _read(data: bytes, in_order: bool = True) -> int:
    """Read ``data`` as a log; the number of steps read (-1: a LogError). ``in_order``:
    step i must be the i-th written step, else the written step of its ``k``."""
    with TemporaryDirectory() as d:
        p = Path(d) / "fuzz.mcap"
        p.write_bytes(data)
        n = 0
        try:
            log = open_log(p)
            for i, step in enumerate(log.iter_steps()):
                k = i if in_order else step.record.k
                assert 0 <= k < STEPS, f"step {i}: k = {k} was never written"
                rec, img = _history()[k]
                same(rec, step.record, f"step {i}")
                got = decode_image(step)
                if img is None:
                    assert got is None, f"step {i}: a frame where none was written"
                else:
                    assert got is not None and np.array_equal(got, img), f"step {i}: frame"
                n += 1
        except LogError as err:
            msg = str(err)
            if str(p) not in msg or "\n" in msg:
                raise AssertionError(f"bad LogError text: {msg!r}") from err
            return -1
        return n


def test_intact_log_reads_whole() -> None:
    assert _read(_log_bytes()) == STEPS


@settings(max_examples=50, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    cut=st.floats(0.0, 1.0),
    flips=st.lists(st.tuples(st.floats(0.0, 1.0), st.integers(1, 255)), max_size=3),
)
def test_cuts_and_flips_only_log_error(cut: float, flips: list[tuple[float, int]]) -> None:
    data = bytearray(_log_bytes())
    for where, mask in flips:
        i = min(int(where * len(data)), len(data) - 1)
        data[i] ^= mask
    n = int(cut * len(data)) if cut < 0.9 else len(data)  # a tenth of the cases uncut
    got = _read(bytes(data[:n]))
    if not flips and n == len(data):
        assert got == STEPS


@settings(max_examples=50, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(start=st.integers(0, 400), flips=st.lists(st.integers(0, 255), min_size=1, max_size=8))
def test_flips_in_header_and_metadata(start: int, flips: list[int]) -> None:
    """The unchunked head of the file (header, metadata, attachments) has no chunk CRC."""
    data = bytearray(_log_bytes())
    for j, mask in enumerate(flips):
        data[(start + 37 * j) % 600] ^= mask or 1
    _read(bytes(data))


@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(op=st.sampled_from(sorted(OPS)), seed=st.integers(0, 2**32 - 1))
def test_fuzz_mutations_only_log_error(op: str, seed: int) -> None:
    data, spans = OPS[op](_log_bytes(), np.random.default_rng(seed))
    assert spans  # (a byte set to a random value may keep its value: data may be intact)
    _read(data, in_order=False)
