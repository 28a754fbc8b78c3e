"""``make fuzz`` (``python -m bench.fuzz``): mutated copies of logs and bags made here
(:mod:`bench.fuzz_seeds`; the mutations of :mod:`bench.fuzz_mutate`) through
``stibvs-replay --json`` and ``stibvs-verify audit``, counted by exit code.

Every case runs both commands' ``main(argv)`` in a worker process (two by default, forked
once the parent has imported and run the stack, so a case pays no start-up), stdout and
stderr captured at the file descriptors; a case that takes longer than the timeout is a
timeout (the worker is killed and forked again). A case is ``KIND/OP/SEED``: the seed of
its mutation's generator, so ``python -m bench.fuzz --case KIND/OP/SEED --keep DIR``
writes that file again and runs it alone. What is counted, per seed kind:

- the exit codes (documented: ``stibvs-replay`` 0, 2, 3 (1 needs ``--expect-reproduce``,
  not given); ``stibvs-verify audit`` 0, 1, 2); any other code, and a Python traceback
  (an exception out of ``main``, or a traceback on stderr), is a fault;
- a failing exit whose stderr is not one line naming the case's file (``lines``);
- a failing ``--json`` replay that printed no JSON object (``no-json``);
- exit 0 on a file whose JPEG/PNG frames differ from the seed's (``frames hit``: read
  back with rosbags, or our reader for a log; fewer, more or changed frames) with neither
  a note, an event nor a decode failure that the intact seed's run does not have
  (``silent``), and of those the ones whose outcome differs (``changed``); raw frames are
  not counted (a changed pixel is a valid frame).

Prints the table and writes it to ``fuzz-results.txt`` (and every case that is a fault,
with the command that reproduces it, to ``fuzz-results.json``).
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import shutil
import sys
import tempfile
import time
import traceback
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from multiprocessing.connection import Connection, wait
from pathlib import Path
from typing import Any

import numpy as np

from bench.fuzz_mutate import OPS
from bench.fuzz_seeds import KINDS, Seed, make_seeds, read_frames
from bench.fuzz_table import judge, outcome, rc_codes, replay_json, signs, table

REPLAY_CODES = (0, 2, 3)
AUDIT_CODES = (0, 1, 2)
TIMEOUT_S = 30.0  # per case (both commands) [s]
PROGRESS = 500  # a line on stderr every this many files
RECYCLE = 400  # cases a worker runs before it is forked again (bounds its memory)
Result = dict[str, Any]


@dataclass(frozen=True)
class Case:
    """One mutated file: the seed kind, the mutation and its generator's seed."""

    kind: str
    op: str
    seed: int

    @property
    def name(self) -> str:
        return f"{self.kind}/{self.op}/{self.seed}"

    @staticmethod
    def parse(text: str) -> Case:
        kind, op, seed = text.split("/")
        if kind not in KINDS or op not in OPS:
            raise ValueError(f"{text}: KIND/OP/SEED with KIND in {KINDS}, OP in {tuple(OPS)}")
        return Case(kind, op, int(seed))


def cases(n: int, base: int, kinds: tuple[str, ...] = KINDS) -> list[Case]:
    """``n`` cases, every kind with every mutation in turn; seeds from ``base``."""
    ops = tuple(OPS)
    seeds = np.random.SeedSequence(base).generate_state(n, dtype=np.uint32)
    return [Case(kinds[i % len(kinds)], ops[(i // len(kinds)) % len(ops)], int(seeds[i]))
            for i in range(n)]


def call(fn: Callable[[list[str]], int], argv: list[str]) -> Result:
    """``fn(argv)`` with file descriptors 1 and 2 captured (and ``sys.stdout``,
    ``sys.stderr`` writing to them, whatever they were: pytest's capture writes elsewhere):
    exit code, stdout, stderr, and the traceback of an exception out of ``fn``."""
    with tempfile.TemporaryFile() as out, tempfile.TemporaryFile() as err:
        sys.stdout.flush()
        sys.stderr.flush()
        saved = os.dup(1), os.dup(2)
        streams = sys.stdout, sys.stderr
        os.dup2(out.fileno(), 1)
        os.dup2(err.fileno(), 2)
        sys.stdout = open(1, "w", encoding="utf-8", closefd=False)  # noqa: SIM115
        sys.stderr = open(2, "w", encoding="utf-8", closefd=False)  # noqa: SIM115
        tb = None
        try:
            rc = fn(argv)
        except SystemExit as e:
            rc = e.code if isinstance(e.code, int) else 2
        except Exception:
            tb, rc = traceback.format_exc(), -1
        finally:
            sys.stdout.close()  # flushes; fd 1 stays open
            sys.stderr.close()
            sys.stdout, sys.stderr = streams
            os.dup2(saved[0], 1)
            os.dup2(saved[1], 2)
            os.close(saved[0])
            os.close(saved[1])
        out.seek(0)
        err.seek(0)
        stdout = out.read().decode(errors="replace")
        stderr = err.read().decode(errors="replace")
    if tb is None and "Traceback (most recent call last)" in stderr:
        tb = stderr
    return {"rc": rc, "stdout": stdout, "stderr": stderr, "traceback": tb}


def run_case(case: Case, seed: Seed, where: Path) -> Result:
    """Write the case's file under ``where`` and run both commands on it."""
    from replay.cli.main import main as replay_main
    from verify.cli import main as verify_main

    shutil.rmtree(where, ignore_errors=True)
    where.mkdir(parents=True)
    path, target = seed.placed(where)
    data, _ = OPS[case.op](seed.target.read_bytes(), np.random.default_rng(case.seed))
    target.write_bytes(data)
    os.environ["STIBVS_DECODE_AHEAD"] = "1" if case.seed % 4 == 0 else "0"
    t0 = time.perf_counter()
    rep = call(replay_main, [str(path), *seed.argv, "--json"])
    aud = call(verify_main, ["audit", str(path), "--json"])
    hit = rep["rc"] == 0 and seed.coding in ("jpeg", "png") and read_frames(path) != seed.frames
    return {"case": case.name, "kind": case.kind, "op": case.op, "where": str(where),
            "replay": rep, "audit": aud, "secs": time.perf_counter() - t0, "frames_hit": hit}


def _work(conn: Connection, seeds: dict[str, Seed], where: Path) -> None:
    while (case := conn.recv()) is not None:
        conn.send(run_case(case, seeds[case.kind], where))


class _Worker:
    """A forked worker process and the case it runs."""

    def __init__(self, seeds: dict[str, Seed], where: Path) -> None:
        self.seeds, self.where = seeds, where
        self.conn, child = mp.get_context("fork").Pipe()
        self.proc = mp.get_context("fork").Process(target=_work, args=(child, seeds, where),
                                                   daemon=True)
        self.proc.start()
        child.close()
        self.case: Case | None = None
        self.t0 = 0.0
        self.done = 0

    def start(self, case: Case) -> None:
        self.case, self.t0 = case, time.perf_counter()
        self.conn.send(case)

    def stop(self, kill: bool = False) -> None:
        if kill:
            self.proc.kill()
        else:
            self.conn.send(None)
        self.proc.join(5)
        self.conn.close()


def run_all(todo: list[Case], seeds: dict[str, Seed], where: Path, workers: int = 2,
            timeout: float = TIMEOUT_S) -> Iterator[Result]:
    """Every case's result (in the order they finish), ``workers`` at a time."""
    queue = list(reversed(todo))
    pool = [_Worker(seeds, where / f"w{i}") for i in range(workers)]
    try:
        while queue or any(w.case for w in pool):
            for i, w in enumerate(pool):
                if w.case is None and w.done >= RECYCLE:
                    w.stop()
                    pool[i] = w = _Worker(seeds, w.where)
                if w.case is None and queue:
                    w.start(queue.pop())
            busy = [w for w in pool if w.case is not None]
            left = min(w.t0 + timeout for w in busy) - time.perf_counter()
            ready = wait([w.conn for w in busy], timeout=max(left, 0.0))
            for i, w in enumerate(pool):
                if w.case is None:
                    continue
                if w.conn in ready:
                    try:
                        res = w.conn.recv()
                    except EOFError:  # the worker died (a crash in C code)
                        res = _lost(w.case, "crashed", time.perf_counter() - w.t0)
                        w.stop(kill=True)
                        pool[i] = _Worker(seeds, w.where)
                    else:
                        w.case, w.done = None, w.done + 1
                    yield res
                elif time.perf_counter() - w.t0 > timeout:
                    yield _lost(w.case, "timeout", timeout)
                    w.stop(kill=True)
                    pool[i] = _Worker(seeds, w.where)
    finally:
        for w in pool:
            w.stop(kill=True)


def _lost(case: Case, why: str, secs: float) -> Result:
    return {"case": case.name, "kind": case.kind, "op": case.op, "lost": why, "secs": secs}


def baseline(seeds: dict[str, Seed]) -> dict[str, tuple[set[str], str]]:
    """The :func:`~bench.fuzz_table.signs` and :func:`~bench.fuzz_table.outcome` of each
    intact seed's replay (run here, which also loads the stack before the workers are
    forked)."""
    from replay.cli.main import main as replay_main

    out = {}
    for kind, seed in seeds.items():
        r = call(replay_main, [str(seed.path), *seed.argv, "--json"])
        if r["rc"] != 0 or r["traceback"]:
            raise RuntimeError(f"the intact {kind} seed fails: {r['stderr'].strip()}")
        js = replay_json(r["stdout"])
        out[kind] = signs(js, str(seed.path.parent)), outcome(js)
    return out


def repro(name: str) -> str:
    """The command that runs one case again."""
    return f"python -m bench.fuzz --case {name} --keep /tmp/fuzz-case"


def fuzz(n: int, base: int = 0, workers: int = 2, timeout: float = TIMEOUT_S,
         kinds: tuple[str, ...] = KINDS, work: Path | None = None
         ) -> tuple[list[Result], list[set[str]], float]:
    """Make the seeds, run ``n`` cases; (results, faults of each, wall time [s] of the
    cases)."""
    tmp = Path(tempfile.mkdtemp(prefix="stibvs-fuzz-")) if work is None else work
    try:
        seeds = make_seeds(tmp / "seeds", kinds)
        base_signs = baseline(seeds)
        t0 = time.perf_counter()
        results = []
        for res in run_all(cases(n, base, kinds), seeds, tmp, workers, timeout):
            results.append(res)
            if len(results) % PROGRESS == 0:
                print(f"fuzz: {len(results)} of {n} files, {time.perf_counter() - t0:.0f} s",
                      file=sys.stderr, flush=True)
        wall = time.perf_counter() - t0
    finally:
        if work is None:
            shutil.rmtree(tmp, ignore_errors=True)
    faults = [judge(r, base_signs, CODES) for r in results]
    return results, faults, wall


CODES = {"replay": REPLAY_CODES, "audit": AUDIT_CODES}


def _one(name: str, keep: str | None) -> int:
    """Run one case in this process and print what both commands printed."""
    case = Case.parse(name)
    tmp = Path(tempfile.mkdtemp(prefix="stibvs-fuzz-"))
    seeds = make_seeds(tmp / "seeds", (case.kind,))
    where = Path(keep) if keep else tmp / "case"
    res = run_case(case, seeds[case.kind], where)
    for cmd in ("replay", "audit"):
        r = res[cmd]
        print(f"== {cmd}: exit {r['rc']}\n-- stdout:\n{r['stdout'][:4000]}\n-- stderr:\n"
              f"{r['stderr'][:4000]}{r['traceback'] or ''}")
    print(f"the file: {where} (frames hit: {res['frames_hit']})")
    if not keep:
        shutil.rmtree(tmp, ignore_errors=True)
    return 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.fuzz", description=__doc__.splitlines()[0])
    ap.add_argument("--cases", type=int, default=10_000, help="mutated files")
    ap.add_argument("--seed", type=int, default=0, help="seed of the cases' seeds")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--timeout", type=float, default=TIMEOUT_S, help="per case [s]")
    ap.add_argument("--kinds", nargs="+", choices=KINDS, default=list(KINDS))
    ap.add_argument("--case", help="run one case KIND/OP/SEED alone (with its output)")
    ap.add_argument("--keep", help="--case: write the mutated file into this folder")
    ap.add_argument("--out", default="fuzz-results", help="the table's file name, no suffix")
    args = ap.parse_args(argv)
    if args.case:
        return _one(args.case, args.keep)
    kinds = tuple(args.kinds)
    results, faults, wall = fuzz(args.cases, args.seed, args.workers, args.timeout, kinds)
    text = table(results, faults, kinds, wall)
    bad = [{"case": r["case"], "faults": sorted(f), "exit": rc_codes(r), "repro": repro(r["case"]),
            "stderr": {c: r[c]["stderr"][-2000:] for c in ("replay", "audit") if c in r},
            "traceback": {c: r[c]["traceback"] for c in ("replay", "audit")
                          if c in r and r[c]["traceback"]}}
           for r, f in zip(results, faults, strict=True) if f]
    print(text)
    for b in bad[:20]:
        print(f"{b['case']}: {', '.join(b['faults'])} ({b['exit']}): {b['repro']}")
    Path(f"{args.out}.txt").write_text(text + "\n", encoding="utf-8")
    Path(f"{args.out}.json").write_text(json.dumps(bad, indent=1) + "\n", encoding="utf-8")
    hard = sum(1 for f in faults if f & {"traceback", "timeout", "crashed", "bad-code"})
    return 1 if hard else 0


if __name__ == "__main__":
    sys.exit(main())
