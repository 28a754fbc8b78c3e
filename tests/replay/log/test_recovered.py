"""Logs a reader could refuse or pass silently, each read or refused in one line: a log
cut before its first complete chunk, the cut-off note in steps and seconds, a corrupt
summary section and bytes after the closing magic (notes, the data section is scanned),
``--expect-reproduce`` where nothing can be reproduced. Faults are plain byte edits of the
fixture logs."""

from __future__ import annotations

import json
import struct
from pathlib import Path
from typing import Any

import pytest
from mcap.records import Chunk
from mcap.stream_reader import StreamReader

from replay.cli.main import main as replay_main
from replay.errors import LogError
from replay.log import open_log
from verify.cli import main as verify_main

REPO = Path(__file__).resolve().parents[3]
FOOTER = 1 + 8 + 8 + 8 + 4  # opcode, length, summary_start, summary_offset_start, summary_crc
SCAN_NOTE = ": ignored, the topics and counts come from a scan of the data section"


def _chunk_ends(path: Path) -> list[int]:
    out = []
    with open(path, "rb") as f:
        for rec in StreamReader(f, emit_chunks=True).records:
            if isinstance(rec, Chunk):
                out.append(f.tell())
    return out


def _summary_start(data: bytes) -> int:
    return int(struct.unpack_from("<Q", data, len(data) - 8 - FOOTER + 9)[0])


def test_cut_before_the_first_chunk(tmp_path: Path, png_log: Path,
                                    capsys: pytest.CaptureFixture[str]) -> None:
    cut = tmp_path / "cut.mcap"
    n = _chunk_ends(png_log)[0] - 10
    cut.write_bytes(png_log.read_bytes()[:n])
    log = open_log(cut)
    assert log.steps == 0 and log.notes == [
        "the log is cut off before its first complete chunk: no complete step"]
    want = (f"{cut}: cut off before its first complete chunk (a writer killed early?): no "
            f"complete step in its {n} bytes")
    with pytest.raises(LogError) as info:
        log.require_steps()
    assert str(info.value) == want
    budget = REPO / "datasets/budgets/ci.toml"
    for argv in (["audit", str(cut)], ["audit", "--json", str(cut)],
                 ["gate", "--budget", str(budget), str(cut), "--junit", str(tmp_path / "j.xml"),
                  "--summary", str(tmp_path / "s.md")]):
        assert verify_main(argv) == 2, argv
        out = capsys.readouterr()
        assert out.err == f"stibvs-verify: error: {want}\n"
        if "--json" in argv:  # one object with the error, also when the audit fails
            d = json.loads(out.out)
            assert (d["error"], d["exit_code"], d["log"]) == (want, 2, str(cut))
        else:
            assert out.out == ""
    assert replay_main([str(cut)]) == 2
    assert capsys.readouterr().err == f"stibvs-replay: error: {want}\n"


def test_cut_note_says_what_was_kept(tmp_path: Path, png_log: Path, history: Any) -> None:
    cut = tmp_path / "cut3.mcap"
    cut.write_bytes(png_log.read_bytes()[: _chunk_ends(png_log)[2] + 5])
    log = open_log(cut)
    steps = list(log.iter_steps())
    assert 0 < len(steps) < len(history)
    last = steps[-1]
    assert log.notes == [f"the log is cut off (no footer, a killed writer?): kept {len(steps)} "
                         f"complete step(s), up to step {last.k} at t = {last.t_ns / 1e9:.3f} s"]
    assert "byte" not in log.notes[0]


@pytest.mark.parametrize("where", ["crc", "parse"])
def test_corrupt_summary_is_a_note(tmp_path: Path, png_log: Path, history: Any,
                                   where: str) -> None:
    data = bytearray(png_log.read_bytes())
    start = _summary_start(bytes(data))
    good = open_log(png_log)
    # inside the first summary record's body (a CRC fault), or its length field (unparsable)
    data[start + (40 if where == "crc" else 5)] ^= 0x10
    bad = tmp_path / f"summary-{where}.mcap"
    bad.write_bytes(bytes(data))
    log = open_log(bad)
    assert len(log.notes) == 1 and log.notes[0].endswith(SCAN_NOTE)
    if where == "crc":
        assert log.notes[0].startswith("the summary section fails its CRC (footer 0x")
    else:
        assert log.notes[0].startswith(f"the summary section cannot be parsed after offset "
                                       f"{start}: ")
    assert log.topics == good.topics and log.steps == len(history)
    assert [s.k for s in log.iter_steps()] == [rec.k for rec, _ in history]


def test_bytes_after_the_footer(tmp_path: Path, png_log: Path, history: Any,
                                capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "appended.mcap"
    bad.write_bytes(png_log.read_bytes() + b"trailing junk\n" * 5)
    log = open_log(bad)
    assert log.notes == ["70 bytes after the closing magic (appended to the file?): ignored"]
    assert log.truncated_at is None and log.steps == len(history)
    assert open_log(png_log).notes == []


def test_expect_reproduce_with_other_flags(capsys: pytest.CaptureFixture[str]) -> None:
    log = REPO / "datasets/logs/paper-self-352.mcap"
    assert replay_main([str(log), "--policy", "periodic", "--expect-reproduce"]) == 2
    assert capsys.readouterr().err == (
        f"stibvs-replay: error: {log}: --expect-reproduce: the flags change the recorded "
        "configuration: trigger.policy = 'periodic' (recorded 'self')\n")
    assert replay_main([str(log), "--plant", "kinematic", "--expect-reproduce"]) == 2
    assert capsys.readouterr().err == (
        f"stibvs-replay: error: {log}: --expect-reproduce: --plant kinematic runs a new closed "
        "loop; only the log plant can reproduce\n")
