"""Fuzz: random cuts and byte flips of a real small log give a clean read or a LogError."""

from __future__ import annotations

from functools import cache
from pathlib import Path
from tempfile import TemporaryDirectory

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from replay.errors import LogError
from replay.log import decode_image, open_log
from replay.types import StepRecord

from .conftest import make_history, write_log  # type: ignore[import-not-found]


@cache
def _log_bytes() -> bytes:
    with TemporaryDirectory() as d:
        p = write_log(Path(d) / "small.mcap", make_history(6), chunk_size=8 * 1024)
        data: bytes = p.read_bytes()
        return data


def _read(data: bytes) -> None:
    with TemporaryDirectory() as d:
        p = Path(d) / "fuzz.mcap"
        p.write_bytes(data)
        try:
            log = open_log(p)
            for step in log.iter_steps():
                if not isinstance(step.record, StepRecord):
                    raise AssertionError("not a StepRecord")
                decode_image(step)
        except LogError as err:
            msg = str(err)
            if str(p) not in msg or "\n" in msg:
                raise AssertionError(f"bad LogError text: {msg!r}") from err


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
    _read(bytes(data[:n]))


@settings(max_examples=50, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(start=st.integers(0, 400), flips=st.lists(st.integers(0, 255), min_size=1, max_size=8))
def test_flips_in_header_and_metadata(start: int, flips: list[int]) -> None:
    """The unchunked head of the file (header, metadata, attachments) has no chunk CRC."""
    data = bytearray(_log_bytes())
    for j, mask in enumerate(flips):
        data[(start + 37 * j) % 600] ^= mask or 1
    _read(bytes(data))
