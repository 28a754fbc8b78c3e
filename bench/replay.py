"""Replay benchmarks: realtime factor and per-stage breakdown on one core, and peak RSS
against log length.

* ``replay_realtime_factor_<policy>``: the paper log (paper scenario, 640x480, 911 steps,
  recorded with its own policy into ``out/bench/paper-<policy>.mcap`` when missing, reused
  otherwise) replayed with its own policy on the ``log`` plant, with a trace output, in a
  fresh subprocess pinned to one CPU (``sched_setaffinity``) with
  ``OMP/OPENBLAS/MKL_NUM_THREADS=1`` set before numpy/casadi load. Factor = logged
  duration (steps * dt) / replay wall time, median of 3 processes. The wall time runs from
  ``open_log`` to the trace's ``finish()`` (interpreter start and imports excluded).
* ``replay_stage_<stage>_ms_<policy>`` / ``..._ms_per_step_<policy>``: the same runs split
  into setup (open_log's checking pass, scenario, engine build), read (MCAP read + CDR
  decode of the steps), decode (PNG decode of the trigger frames), track (VTA), solve
  (MPC), decide (``TriggerPolicy.decide``), write (the trace writer sink and its finish),
  compare (the reproduction check against the logged steps) and other (the remainder:
  engine loop, summary accumulator). Medians per stage over the 3 runs; in each run the
  stages sum to its wall time.
* ``replay_plain_realtime_factor_<policy>``: the same figure for one plain
  :func:`replay.run.replay_log` call (no instrumentation), a check of the replica above.
* ``replay_rss_ratio_10x``: (peak RSS - RSS after imports) replaying a log recorded 10x
  longer (``run.steps = 9110``) over the same for a 911-step log; both periodic at
  320x240 (``scaled(sc, 320)``) to keep the recording affordable, each in a fresh process.

The recordings run in subprocesses; a recording that outlives its budget is stopped with
SIGINT (the recorder then finishes a valid, shorter log) and the rows name the factor
actually reached. Importing this module loads no numpy (the pinned child needs that).
"""

from __future__ import annotations

import json
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = ROOT / "datasets" / "scenarios" / "paper.toml"
OUT = ROOT / "out" / "bench"
POLICIES = ("periodic", "self")
STEPS = 911
FACTOR = 10
RSS_WIDTH = 320
RUNS = 3
#: wall-time budget of one recording [s]; past it the recorder gets SIGINT
RECORD_BUDGET_S = 480.0
STAGES = ("setup", "read", "decode", "track", "solve", "decide", "write", "compare", "other")
THREAD_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


def _say(msg: str) -> None:
    print(f"[bench.replay] {msg}", file=sys.stderr, flush=True)


# --- recordings -------------------------------------------------------------------------


def _record_child(out: str, policy: str, steps: int, width: int) -> None:
    """Child process: record the paper scenario into ``out`` and a ``.record.json`` sidecar."""
    from replay.config.scenario import load_scenario, scaled
    from sim_recorder.record import record

    sc = load_scenario(SCENARIO).replace(run={"steps": steps}, trigger={"policy": policy})
    if width != sc.camera.width:
        sc = scaled(sc, width)
    t0 = time.perf_counter()
    rr = record(sc, out, force=True)
    info = {"wall_s": time.perf_counter() - t0, "steps": rr.result.steps, "width": width,
            "height": sc.camera.height, "policy": policy, "renderer": rr.renderer,
            "interrupted": rr.interrupted, "requested_steps": steps}
    Path(out + ".record.json").write_text(json.dumps(info) + "\n")


def ensure_log(name: str, policy: str, steps: int, width: int) -> tuple[Path, dict[str, Any]]:
    """``out/bench/<name>``, recorded now if missing; with its recording info (``wall_s``,
    ``steps``, ``recorded_now``; from the sidecar when the log is reused)."""
    path = OUT / name
    side = Path(str(path) + ".record.json")
    if path.exists():
        info: dict[str, Any] = json.loads(side.read_text()) if side.exists() else {}
        info["recorded_now"] = False
        if "steps" not in info:
            from replay.log import open_log

            info["steps"] = open_log(path).steps
        _say(f"reusing {path} ({info['steps']} steps)")
        return path, info
    OUT.mkdir(parents=True, exist_ok=True)
    _say(f"recording {path}: {policy}, {steps} steps, width {width} ...")
    t0 = time.perf_counter()
    proc = subprocess.Popen([sys.executable, "-m", "bench.replay", "record", str(path), policy,
                             str(steps), str(width)], cwd=ROOT, stdout=subprocess.DEVNULL)
    try:
        proc.wait(timeout=RECORD_BUDGET_S)
    except subprocess.TimeoutExpired:
        _say(f"recording past its {RECORD_BUDGET_S:.0f} s budget: SIGINT (finishes a shorter log)")
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout=120)
    if proc.returncode != 0 or not path.exists():
        raise RuntimeError(f"recording {path} failed (exit {proc.returncode})")
    info = json.loads(side.read_text())
    info["recorded_now"] = True
    _say(f"recorded {path}: {info['steps']} steps in {time.perf_counter() - t0:.1f} s")
    return path, info


# --- the instrumented replay ------------------------------------------------------------


class TimedSink:
    """Any engine sink, with the wall time spent in it [ms]."""

    def __init__(self, inner: Any) -> None:
        self.inner = inner
        self.ms = 0.0

    def add_step(self, rec: Any, obs: Any) -> None:
        t0 = time.perf_counter()
        self.inner.add_step(rec, obs)
        self.ms += (time.perf_counter() - t0) * 1e3


def stage_breakdown(log: str | Path, output: str | Path, policy: str | None = None,
                    steps: int | None = None) -> dict[str, Any]:
    """Replay ``log`` on the log plant like :func:`replay.run.replay_log` does (same sinks:
    the reproduction check and a trace written to ``output``), timing each stage.

    Returns ``wall_ms``, ``stages_ms`` (the :data:`STAGES`, summing to ``wall_ms``;
    ``other`` is the remainder), ``steps``, ``dt``, ``vta_calls``, ``frames_decoded``,
    ``reproduced`` and ``policy``.
    """
    from replay.engine.build import build_engine
    from replay.engine.engine import WriterSink
    from replay.engine.replay import logged_scenario, reference_image, trace_writer
    from replay.engine.reproduce import ReproductionSink
    from replay.log import LogReader, open_log
    from replay.plants.logplant import LogPlant
    from replay.stack.scene import build_scene
    from replay.stack.trigger import TriggerPolicy
    from replay.types import F64, Decision, Observation, Plan

    class TimedPlant(LogPlant):
        def __init__(self, reader: LogReader) -> None:
            super().__init__(reader)
            self.observe_ms = 0.0

        def observe(self, k: int, need_image: bool) -> Observation:
            t0 = time.perf_counter()
            obs = super().observe(k, need_image)
            self.observe_ms += (time.perf_counter() - t0) * 1e3
            return obs

    class TimedPolicy(TriggerPolicy):
        def __init__(self, inner: TriggerPolicy) -> None:  # a copy of inner's state
            self.__dict__.update(inner.__dict__)
            self.ms = 0.0

        def decide(self, plan: Plan, depths: F64 | None = None) -> Decision:
            t0 = time.perf_counter()
            dec = super().decide(plan, depths)
            self.ms += (time.perf_counter() - t0) * 1e3
            return dec

    t_start = time.perf_counter()
    reader = open_log(log)
    recorded = logged_scenario(reader)
    sc = recorded
    if policy is not None and policy != recorded.trigger.policy:
        sc = recorded.replace(trigger={"policy": policy})
    same = sc.controller_hash() == reader.meta.get("controller_hash", recorded.controller_hash())
    plant = TimedPlant(reader)
    cmp_sink = ReproductionSink(plant, strict=same)
    engine = build_engine(sc, build_scene(sc), reference_image=reference_image(reader))
    timed_policy = TimedPolicy(engine.policy)
    engine.policy = timed_policy
    writer = trace_writer(output, True, sc, str(reader.path), "log")

    trace = TimedSink(WriterSink(writer, frames=False))
    compare = TimedSink(cmp_sink)
    t_run = time.perf_counter()
    try:
        res = engine.run(plant, steps or sc.run.steps, sinks=[compare, trace])
    except BaseException:
        writer.abort()
        raise
    t_fin = time.perf_counter()
    writer.finish()
    t_end = time.perf_counter()
    wall = (t_end - t_start) * 1e3
    st = {
        "setup": (t_run - t_start) * 1e3,
        "read": plant.observe_ms - res.decode_ms_total,
        "decode": res.decode_ms_total,
        "track": res.vta_ms_total,
        "solve": res.mpc_ms_total,
        "decide": timed_policy.ms,
        "write": trace.ms + (t_end - t_fin) * 1e3,
        "compare": compare.ms,
    }
    st["other"] = wall - sum(st.values())
    return {"wall_ms": wall, "stages_ms": st, "steps": res.steps, "dt": sc.mpc.dt,
            "vta_calls": res.vta_calls, "frames_decoded": plant.frames_decoded,
            "reproduced": cmp_sink.cmp.reproduced if same else None,
            "policy": sc.trigger.policy}


def _plain_child(log: str, output: str) -> dict[str, Any]:
    from replay.engine.replay import replay_log

    t0 = time.perf_counter()
    rr = replay_log(log, {}, plant="log", output=output, force=True)
    wall = (time.perf_counter() - t0) * 1e3
    return {"wall_ms": wall, "steps": rr.result.steps, "reproduced": rr.reproduced}


def _vm(field: str) -> float:
    """A ``/proc/self/status`` field [MB]."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith(field + ":"):
            return int(line.split()[1]) / 1024.0
    raise RuntimeError(f"no {field} in /proc/self/status")


def _rss_child(log: str, output: str) -> dict[str, Any]:
    """Child: RSS after importing everything, then one replay, then the peak [MB]."""
    import casadi  # noqa: F401
    import cv2  # noqa: F401
    import mcap.stream_reader  # noqa: F401
    import numpy  # noqa: F401

    import replay.engine.build
    import replay.engine.replay
    import replay.engine.reproduce
    import replay.log
    import replay.plants.logplant
    import replay.stack.mpc
    import replay.stack.tracking  # noqa: F401

    after_imports = _vm("VmRSS")
    res = replay_log_quiet(log, output)
    # VmHWM, the peak of this address space: getrusage's ru_maxrss survives exec on Linux
    # and would report the (larger) parent that forked this child
    return {"after_imports_mb": after_imports, "peak_mb": _vm("VmHWM"), "steps": res}


def replay_log_quiet(log: str, output: str) -> int:
    """One plain replay of ``log`` on the log plant with a trace; the number of steps."""
    from replay.engine.replay import replay_log

    return replay_log(log, {}, plant="log", output=output, force=True).result.steps


def _child_main(argv: list[str]) -> None:
    """``python -m bench.replay MODE ...`` (the subprocesses of :func:`bench_replay`)."""
    mode = argv[0]
    if mode == "record":
        _record_child(argv[1], argv[2], int(argv[3]), int(argv[4]))
        return
    cpu = int(argv[3])
    if cpu >= 0:
        os.sched_setaffinity(0, {cpu})  # before numpy/casadi load
    os.environ.update(THREAD_ENV)
    if mode == "stages":
        out = stage_breakdown(argv[1], argv[2])
    elif mode == "plain":
        out = _plain_child(argv[1], argv[2])
    elif mode == "rss":
        out = _rss_child(argv[1], argv[2])
    else:
        raise SystemExit(f"unknown mode {mode!r}")
    out["affinity"] = sorted(os.sched_getaffinity(0))
    print("RESULT " + json.dumps(out), flush=True)


def run_child(mode: str, log: Path, cpu: int) -> dict[str, Any]:
    """Run one measurement (``stages``, ``plain`` or ``rss``) of ``log`` in a fresh
    ``python -m bench.replay`` process pinned to ``cpu``; its ``RESULT`` record."""
    with tempfile.TemporaryDirectory(prefix="bench-replay-") as tmp:
        env = {**os.environ, **THREAD_ENV}
        proc = subprocess.run(
            [sys.executable, "-m", "bench.replay", mode, str(log), str(Path(tmp) / "trace.mcap"),
             str(cpu)], cwd=ROOT, env=env, capture_output=True, text=True, check=False)
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("RESULT ")]
    if proc.returncode != 0 or not lines:
        raise RuntimeError(f"bench.replay {mode} {log} failed (exit {proc.returncode}):\n"
                           f"{proc.stderr[-3000:]}")
    result: dict[str, Any] = json.loads(lines[-1].removeprefix("RESULT "))
    return result


# --- the suite --------------------------------------------------------------------------


def _row(name: str, value: float, unit: str) -> dict[str, Any]:
    return {"name": name, "value": float(value), "unit": unit}


def _realtime_rows(policy: str, log: Path, cpu: int) -> list[dict[str, Any]]:
    runs = []
    for i in range(RUNS):
        r = run_child("stages", log, cpu)
        if r["affinity"] != [cpu]:
            raise RuntimeError(f"the replay child ran on CPUs {r['affinity']}, not [{cpu}]")
        _say(f"  {policy} run {i + 1}: {r['wall_ms']:.0f} ms, {r['steps']} steps, "
             f"{r['vta_calls']} VTA calls, reproduced {r['reproduced']}")
        runs.append(r)
    plain = [run_child("plain", log, cpu)]
    steps, dt = runs[0]["steps"], runs[0]["dt"]
    wall = statistics.median(r["wall_ms"] for r in runs)
    plain_wall = statistics.median(r["wall_ms"] for r in plain)
    rows = [
        _row(f"replay_realtime_factor_{policy}", steps * dt / (wall / 1e3), "x"),
        _row(f"replay_wall_ms_{policy}", wall, f"ms (1 CPU, {steps} steps, 640x480)"),
        _row(f"replay_plain_realtime_factor_{policy}", steps * dt / (plain_wall / 1e3),
             "x (replay_log, no instrumentation)"),
        _row(f"replay_vta_calls_{policy}", runs[0]["vta_calls"], "calls"),
        _row(f"replay_reproduced_{policy}", 1.0 if runs[0]["reproduced"] else 0.0, "bool"),
    ]
    for stage in STAGES:
        ms = statistics.median(r["stages_ms"][stage] for r in runs)
        rows.append(_row(f"replay_stage_{stage}_ms_{policy}", ms, "ms total"))
        rows.append(_row(f"replay_stage_{stage}_ms_per_step_{policy}", ms / steps, "ms/step"))
    return rows


def _rss_rows(cpu: int) -> list[dict[str, Any]]:
    log1, _ = ensure_log(f"paper-periodic-{RSS_WIDTH}.mcap", "periodic", STEPS, RSS_WIDTH)
    t0 = time.perf_counter()
    logn, info = ensure_log(f"paper-periodic-{FACTOR}x.mcap", "periodic", STEPS * FACTOR,
                            RSS_WIDTH)
    rows: list[dict[str, Any]] = []
    rec_s = float(info.get("wall_s", float("nan")))
    how = "recorded in this run" if info["recorded_now"] else "recorded earlier, reused"
    rows.append(_row(f"record_s_paper_periodic_{FACTOR}x_{RSS_WIDTH}",
                     rec_s, f"s ({info['steps']} steps at {RSS_WIDTH}px, {how})"))
    if info["recorded_now"]:
        _say(f"the {FACTOR}x recording took {time.perf_counter() - t0:.0f} s")
    factor = round(int(info["steps"]) / STEPS, 1)
    tag = f"{FACTOR}x" if int(info["steps"]) == STEPS * FACTOR else f"{factor:g}x"
    r1 = run_child("rss", log1, cpu)
    rn = run_child("rss", logn, cpu)
    g1 = r1["peak_mb"] - r1["after_imports_mb"]
    gn = rn["peak_mb"] - rn["after_imports_mb"]
    _say(f"RSS 1x: {r1}; {tag}: {rn}")
    unit = f"MB ({RSS_WIDTH}x{RSS_WIDTH * 3 // 4} periodic log)"
    rows += [
        _row(f"replay_rss_ratio_{tag}", gn / g1,
             f"x ((peak - after imports), {rn['steps']} vs {r1['steps']} steps, "
             f"{RSS_WIDTH}x{RSS_WIDTH * 3 // 4})"),
        _row("replay_rss_peak_mb_1x", r1["peak_mb"], unit),
        _row(f"replay_rss_peak_mb_{tag}", rn["peak_mb"], unit),
        _row("replay_rss_growth_mb_1x", g1, unit + " above after-imports"),
        _row(f"replay_rss_growth_mb_{tag}", gn, unit + " above after-imports"),
        _row("replay_rss_after_imports_mb", r1["after_imports_mb"], "MB"),
    ]
    return rows


def bench_replay() -> list[dict[str, Any]]:
    """The suite ``bench/run.py`` calls (see the module docstring)."""
    t0 = time.perf_counter()
    cpu = max(os.sched_getaffinity(0))
    rows: list[dict[str, Any]] = []
    logs = {p: ensure_log(f"paper-{p}.mcap", p, STEPS, 640) for p in POLICIES}
    for p, (_, info) in logs.items():
        if info.get("wall_s") is not None:
            how = "recorded in this run" if info["recorded_now"] else "recorded earlier, reused"
            rows.append(_row(f"record_s_paper_{p}", float(info["wall_s"]),
                             f"s ({info['steps']} steps at 640x480, {how})"))
    for p, (path, _) in logs.items():
        _say(f"replaying {path.name} with policy {p} on CPU {cpu} ({RUNS} runs) ...")
        rows += _realtime_rows(p, path, cpu)
    _say("RSS against log length ...")
    rows += _rss_rows(cpu)
    _say(f"done in {time.perf_counter() - t0:.0f} s")
    return rows


if __name__ == "__main__":
    if len(sys.argv) > 1:
        _child_main(sys.argv[1:])
    else:
        for row in bench_replay():
            print(f"{row['name']:44s} {row['value']:12.3f} {row['unit']}")
