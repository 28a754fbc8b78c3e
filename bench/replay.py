"""Replay benchmarks: realtime factor and per-stage breakdown of the function
``stibvs-replay`` calls, whole-process figures, log size, and peak RSS against log length.

* ``replay_realtime_factor_<policy>``: the paper log (paper scenario, 640x480, 911 steps,
  recorded with its own policy into ``out/bench/paper-<policy>.mcap`` when missing, reused
  otherwise) replayed by :func:`replay.runs.log.replay_log` (plant ``log``, a trace output, the
  reproduction check: what ``stibvs-replay LOG -o TRACE`` runs) in a fresh subprocess
  pinned to one CPU (``sched_setaffinity``) with ``OMP/OPENBLAS/MKL_NUM_THREADS=1`` set
  before numpy/casadi load. Factor = logged duration (steps * dt) / wall time of the
  ``replay_log`` call (opening the log included, interpreter start and imports excluded),
  median of 5 processes (taken in turn with the other replay figures, one of each per
  round, so a drift of the machine's speed moves them alike).
* ``replay_realtime_factor_periodic_2core``: the same on two CPUs, where the log is read
  (and its recorded trigger frames tracked ahead) by a child process (``--cpus 2``; the
  one-CPU child runs ``--cpus 1``: see :mod:`replay.runs.cpus`).
  ``replay_speedup_2core``: the 1-CPU over the 2-CPU median wall time of those runs.
* ``replay_stage_<stage>_ms_per_step_<policy>``: the same runs split by the
  :class:`replay.engine.engine.StageTimes` that ``replay_log`` fills: setup (opening and
  checking the log, scenario, engine build), read (MCAP read + CDR decode of the steps: the
  plant's ``observe`` minus the frame decode; on two CPUs the wait for the reading
  process), decode (the frames of the trigger steps), track (VTA calls on the engine's
  thread; on two CPUs the reading process tracks the recorded trigger frames ahead,
  :mod:`replay.engine.track_ahead`, and ``replay_track_ahead_ms_per_step_<policy>`` gives that
  time apart), solve (MPC), decide (``TriggerPolicy.decide``), write (the trace sink and
  its finish), compare (the reproduction check), summary (the run's accumulator) and other
  (the remainder: the engine's own step logic). Medians per stage over the runs.
* ``replay_process_realtime_factor``: logged duration / wall time of the whole
  ``stibvs-replay LOG --plant log --json -o TRACE`` process on one CPU (start-up
  included), median of 5; ``cli_startup_s``: ``stibvs-replay --help``, median of 5.
* ``log_mb_per_1000_frames``: the periodic paper log's size per 1000 frames [MB].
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
RUNS = 5  # processes per replay figure (the machine moves by 10 % between runs)
#: wall-time budget of one recording [s]; past it the recorder gets SIGINT
RECORD_BUDGET_S = 480.0
STAGES = ("setup", "read", "decode", "track", "solve", "decide", "write", "compare", "summary",
          "other")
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


# --- the replay, timed on the CLI's own function ----------------------------------------


def replay_child(log: str, output: str) -> dict[str, Any]:
    """One :func:`replay.runs.log.replay_log` call (the function ``stibvs-replay`` calls),
    forced to the CPUs this process may use (``cpus`` 2 on two or more, else 1), timed as a
    whole and split into the stages of its own :class:`replay.engine.engine.StageTimes`."""
    from replay.engine.engine import StageTimes
    from replay.runs.log import replay_log

    times = StageTimes()
    t0 = time.perf_counter()
    cpus = "2" if len(os.sched_getaffinity(0)) >= 2 else "1"
    rr = replay_log(log, {}, plant="log", output=output, force=True, times=times, cpus=cpus)
    wall = (time.perf_counter() - t0) * 1e3
    res = rr.result
    sinks = dict(times.sinks)
    st = {
        "setup": times.setup,
        "read": times.observe - res.decode_ms_total,
        "decode": res.decode_ms_total,
        "track": res.vta_ms_total - res.vta_ms_ahead,
        "solve": res.mpc_ms_total,
        "decide": times.decide,
        "write": sinks.pop("WriterSink", 0.0) + times.finish,
        "compare": sinks.pop("ReproductionSink", 0.0),
        "summary": times.summary + sum(sinks.values()),
    }
    st["other"] = wall - sum(st.values())
    return {"wall_ms": wall, "stages_ms": st, "steps": res.steps,
            "vta_calls": res.vta_calls, "mpc_solves": res.mpc_solves,
            "vta_calls_ahead": res.vta_calls_ahead, "track_ahead_ms": res.vta_ms_ahead,
            "reproduced": rr.reproduced, "policy": rr.policy}


def tracker_child(log: str) -> dict[str, Any]:
    """The blob tracker on every frame of ``log`` (a periodic recording), with the
    prediction the replay gives it (the previous plan's next state; s(0) at step 0): the
    median of its own ``ms`` per call, and the calls that fell back to a wider search."""
    import numpy as np

    from replay.engine.build import build_tracker
    from replay.log import decode_image, open_log
    from replay.log.provenance import logged_scenario
    from replay.types import Observation

    reader = open_log(log)
    sc = logged_scenario(reader)
    tracker = build_tracker(sc)
    pred: Any = np.asarray(sc.target.initial_features, dtype=float)
    ms = []
    for step in reader.iter_steps():
        image = decode_image(step)
        ms.append(tracker.track(Observation(step.k, step.t_ns, image=image), pred).ms)
        plan = step.record.plan
        pred = plan.states[1] if plan is not None else None
    return {"median_ms": float(np.median(ms)), "calls": len(ms),
            "p95_ms": float(np.percentile(ms, 95))}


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
    import replay.log
    import replay.plants.logplant
    import replay.runs.log
    import replay.runs.reproduce
    import replay.stack.mpc
    import replay.stack.tracking  # noqa: F401

    after_imports = _vm("VmRSS")
    res = replay_log_quiet(log, output)
    # VmHWM, the peak of this address space: getrusage's ru_maxrss survives exec on Linux
    # and would report the (larger) parent that forked this child
    return {"after_imports_mb": after_imports, "peak_mb": _vm("VmHWM"), "steps": res}


def replay_log_quiet(log: str, output: str) -> int:
    """One plain replay of ``log`` on the log plant with a trace; the number of steps."""
    from replay.runs.log import replay_log

    return replay_log(log, {}, plant="log", output=output, force=True).result.steps


def _child_main(argv: list[str]) -> None:
    """``python -m bench.replay MODE ...`` (the subprocesses of :func:`bench_replay`)."""
    mode = argv[0]
    if mode == "record":
        _record_child(argv[1], argv[2], int(argv[3]), int(argv[4]))
        return
    cpus = {int(c) for c in argv[3].split(",")}
    os.sched_setaffinity(0, cpus)  # before numpy/casadi load
    os.environ.update(THREAD_ENV)
    if mode == "replay":
        out = replay_child(argv[1], argv[2])
    elif mode == "tracker":
        out = tracker_child(argv[1])
    elif mode == "rss":
        out = _rss_child(argv[1], argv[2])
    else:
        raise SystemExit(f"unknown mode {mode!r}")
    out["affinity"] = sorted(os.sched_getaffinity(0))
    print("RESULT " + json.dumps(out), flush=True)


def run_child(mode: str, log: Path, cpus: list[int]) -> dict[str, Any]:
    """Run one measurement (``replay``, ``tracker`` or ``rss``) of ``log`` in a fresh
    ``python -m bench.replay`` process pinned to ``cpus``; its ``RESULT`` record. On two
    CPUs or more the child replays with a reader process (``--cpus 2``: the ``_2core``
    row)."""
    with tempfile.TemporaryDirectory(prefix="bench-replay-") as tmp:
        env = {**os.environ, **THREAD_ENV}
        proc = subprocess.run(
            [sys.executable, "-m", "bench.replay", mode, str(log), str(Path(tmp) / "trace.mcap"),
             ",".join(map(str, cpus))], cwd=ROOT, env=env, capture_output=True, text=True,
            check=False)
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("RESULT ")]
    if proc.returncode != 0 or not lines:
        raise RuntimeError(f"bench.replay {mode} {log} failed (exit {proc.returncode}):\n"
                           f"{proc.stderr[-3000:]}")
    result: dict[str, Any] = json.loads(lines[-1].removeprefix("RESULT "))
    if result["affinity"] != sorted(cpus):
        raise RuntimeError(f"the replay child ran on CPUs {result['affinity']}, not {cpus}")
    return result


def process_wall_s(argv: list[str], cpus: list[int], ok: tuple[int, ...] = (0,)) -> float:
    """Wall time [s] of one whole command (interpreter start-up and imports included),
    pinned to ``cpus``; its output is discarded, an exit code not in ``ok`` raises."""
    env = {**os.environ, **THREAD_ENV}
    t0 = time.perf_counter()
    proc = subprocess.run(argv, cwd=ROOT, env=env, capture_output=True, text=True, check=False,
                          preexec_fn=lambda: os.sched_setaffinity(0, set(cpus)))
    wall = time.perf_counter() - t0
    if proc.returncode not in ok:
        raise RuntimeError(f"{' '.join(argv)} failed (exit {proc.returncode}):\n"
                           f"{proc.stderr[-2000:]}")
    return wall


# --- the suite --------------------------------------------------------------------------


def _row(name: str, value: float, unit: str) -> dict[str, Any]:
    return {"name": name, "value": float(value), "unit": unit}


def _interleaved(specs: list[tuple[str, Path, list[int], str]]) -> list[list[dict[str, Any]]]:
    """``RUNS`` replay children of each (policy, log, cpus, suffix), taken in turn (one of
    each per round), so a drift of the shared machine's speed moves them alike."""
    runs: list[list[dict[str, Any]]] = [[] for _ in specs]
    for i in range(RUNS):
        for (policy, log, cpus, suffix), got in zip(specs, runs, strict=True):
            r = run_child("replay", log, cpus)
            _say(f"  {policy}{suffix} run {i + 1}: {r['wall_ms']:.0f} ms, {r['steps']} steps, "
                 f"{r['vta_calls']} VTA calls, reproduced {r['reproduced']}")
            got.append(r)
    return runs


def _realtime_rows(policy: str, runs: list[dict[str, Any]], cpus: list[int], dt: float,
                   suffix: str = "") -> list[dict[str, Any]]:
    steps = runs[0]["steps"]
    walls = sorted(r["wall_ms"] for r in runs)
    wall = statistics.median(walls)
    factors = ", ".join(f"{steps * dt / (w / 1e3):.1f}" for w in reversed(walls))
    tag = f"{policy}{suffix}"
    rows = [
        _row(f"replay_realtime_factor_{tag}", steps * dt / (wall / 1e3),
             f"x (replay_log, {len(cpus)} CPU, {steps} steps; runs min..max {factors})"),
        _row(f"replay_wall_ms_{tag}", wall, f"ms ({len(cpus)} CPU, {steps} steps)"),
    ]
    if not suffix:
        rows += [_row(f"replay_vta_calls_{tag}", runs[0]["vta_calls"], "calls"),
                 _row(f"replay_mpc_solves_{tag}", runs[0]["mpc_solves"], "solves"),
                 _row(f"replay_reproduced_{tag}", 1.0 if runs[0]["reproduced"] else 0.0,
                      "bool")]
    for stage in STAGES:
        ms = statistics.median(r["stages_ms"][stage] for r in runs)
        rows.append(_row(f"replay_stage_{stage}_ms_per_step_{tag}", ms / steps, "ms/step"))
    if any(r["vta_calls_ahead"] for r in runs):  # two CPUs: tracked in the reading process
        rows += [_row(f"replay_vta_calls_ahead_{tag}", runs[0]["vta_calls_ahead"],
                      "calls (tracked ahead by the reading process)"),
                 _row(f"replay_track_ahead_ms_per_step_{tag}",
                      statistics.median(r["track_ahead_ms"] for r in runs) / steps,
                      "ms/step (in the reading process: not part of the wall time above)")]
    return rows


def _process_rows(log: Path, cpu: int, dt: float, steps: int) -> list[dict[str, Any]]:
    """``replay_process_realtime_factor`` and ``cli_startup_s`` (whole processes, 1 CPU)."""
    exe = str(Path(sys.executable).parent / "stibvs-replay")
    with tempfile.TemporaryDirectory(prefix="bench-process-") as tmp:
        walls = [process_wall_s([exe, str(log), "--plant", "log", "--json", "-o",
                                 str(Path(tmp) / "trace.mcap"), "--force"], [cpu])
                 for _ in range(RUNS)]
    helps = [process_wall_s([exe, "--help"], [cpu]) for _ in range(5)]
    wall = statistics.median(walls)
    return [
        _row("replay_process_realtime_factor", steps * dt / wall,
             f"x (stibvs-replay on the paper log, 1 CPU, start-up included; {wall:.2f} s)"),
        _row("cli_startup_s", statistics.median(helps), "s (stibvs-replay --help, 1 CPU)"),
    ]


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
    r1 = run_child("rss", log1, [cpu])
    rn = run_child("rss", logn, [cpu])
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
    from replay.config.scenario import load_scenario

    t0 = time.perf_counter()
    dt = load_scenario(SCENARIO).mpc.dt
    allowed = sorted(os.sched_getaffinity(0))
    cpu = allowed[-1]
    rows: list[dict[str, Any]] = []
    logs = {p: ensure_log(f"paper-{p}.mcap", p, STEPS, 640) for p in POLICIES}
    for p, (_, info) in logs.items():
        if info.get("wall_s") is not None:
            how = "recorded in this run" if info["recorded_now"] else "recorded earlier, reused"
            rows.append(_row(f"record_s_paper_{p}", float(info["wall_s"]),
                             f"s ({info['steps']} steps at 640x480, {how})"))
    periodic, info = logs["periodic"]
    mb = periodic.stat().st_size / 1e6
    rows.append(_row("log_mb_per_1000_frames", mb / info["steps"] * 1000,
                     f"MB (paper log, 640x480, {mb:.1f} MB for {info['steps']} frames)"))
    specs = [(p, path, [cpu], "") for p, (path, _) in logs.items()]
    if len(allowed) >= 2:
        specs.append(("periodic", periodic, allowed[-2:], "_2core"))
    _say(f"replaying {', '.join(f'{p}{x} on CPUs {c}' for p, _, c, x in specs)}, {RUNS} runs "
         "each, in turn ...")
    runs = _interleaved(specs)
    for (p, _, cpus, suffix), got in zip(specs, runs, strict=True):
        rows += _realtime_rows(p, got, cpus, dt, suffix)
    if len(allowed) >= 2:
        one = statistics.median(r["wall_ms"] for r in runs[0])
        two = statistics.median(r["wall_ms"] for r in runs[-1])
        rows.append(_row("replay_speedup_2core", one / two,
                         "x (periodic: median wall on 1 CPU / on 2 CPUs, runs taken in turn)"))
    tr = run_child("tracker", periodic, [cpu])
    rows += [_row("tracker_blobs_ms", tr["median_ms"],
                  f"ms (median, {tr['calls']} sim frames of the paper log, 640x480, with the "
                  "replay's prediction, 1 CPU)"),
             _row("tracker_blobs_p95_ms", tr["p95_ms"], "ms")]
    _say("whole stibvs-replay processes ...")
    rows += _process_rows(periodic, cpu, dt, int(info["steps"]))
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
