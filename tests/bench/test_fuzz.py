"""``make fuzz`` in small: 240 mutated files (40 of each seed kind, every mutation) through
``stibvs-replay --json`` and ``stibvs-verify audit`` in two workers: no traceback, no
timeout, no crash, every exit code one the commands document; every failing exit one
line on stderr naming the file, and ``--json`` one object whatever the exit."""

from __future__ import annotations

from collections import Counter
from pathlib import Path

from bench.fuzz import fuzz
from bench.fuzz_mutate import OPS
from bench.fuzz_seeds import KINDS

CASES = 240


def test_fuzz_sample(tmp_path: Path) -> None:
    results, faults, _ = fuzz(CASES, base=1, workers=2, work=tmp_path)
    assert len(results) == CASES
    assert Counter(r["kind"] for r in results) == dict.fromkeys(KINDS, CASES // len(KINDS))
    assert {r["op"] for r in results} == set(OPS)
    hard = [(r["case"], sorted(f)) for r, f in zip(results, faults, strict=True)
            if f & {"traceback", "timeout", "crashed", "bad-code", "lines", "no-file",
                    "no-json"}]
    assert not hard, hard
    codes = Counter(r["replay"]["rc"] for r in results)
    assert codes[0] and codes[2]  # whole replays and refused files both
