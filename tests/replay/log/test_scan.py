"""open_log's quick check of a complete log (top-level records, the data section's CRC,
the summary) finds what the thorough one (every chunk decompressed) finds."""

from __future__ import annotations

from pathlib import Path

import pytest

from replay.errors import LogError
from replay.log import open_log

REF = Path(__file__).resolve().parents[3] / "datasets" / "logs" / "paper-self-352.mcap"


def _facts(path: Path, thorough: bool) -> tuple[object, ...]:
    r = open_log(path, thorough=thorough)
    return (r.meta, r.attachments, r.topics, r.steps, r.last_step, r.last_t_ns, r.notes,
            r.truncated_at, r.profile)


def test_quick_and_thorough_agree_on_the_reference_log() -> None:
    quick = _facts(REF, False)
    assert quick == _facts(REF, True)
    assert quick[3] == 170 and quick[4] == 169  # steps, last step


def test_a_flipped_byte_in_a_middle_chunk_is_found_by_the_quick_check(tmp_path: Path) -> None:
    data = bytearray(REF.read_bytes())
    data[len(data) // 2] ^= 0x04
    bad = tmp_path / "flipped.mcap"
    bad.write_bytes(bytes(data))
    with pytest.raises(LogError, match=f"^{bad}: (CRC mismatch in chunk|corrupt chunk)"):
        open_log(bad)
