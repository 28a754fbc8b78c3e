"""``stibvs-replay LOG --policy self``: re-run the tracker, the MPC and a trigger policy
over a recorded log, offline and deterministically.

Exit codes:

====  =====================================================================
0     the replay ran (and reproduced the recording, when asked)
1     ``--expect-reproduce`` and the replay did not reproduce the recording
2     bad input: a missing, empty, foreign, corrupt or unreadable log, a log cut off
      before its first complete step, a scenario or topic map that does not validate, a
      bad flag value, ``--expect-reproduce`` where nothing can be reproduced (a real
      robot's bag, another configuration, a closed-loop plant)
3     tracked nothing: no step had a tracked feature (the line says the first reason:
      frame size, decoding, marker not found); no error figure is printed
130   interrupted (Ctrl-C)
====  =====================================================================
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from replay.cli.common import (
    EXIT_FAIL,
    EXIT_NOTHING_TRACKED,
    EXIT_OK,
    Parser,
    ProgressSink,
    add_topic_flags,
    catalogue,
    check_output_file,
    command,
    one_of,
    print_json,
    stdout_to_stderr,
    topic_flags,
)
from replay.errors import ConfigError
from replay.plants.registry import PLANTS, plant_choices
from replay.policy import POLICIES
from replay.runs.inputs import READERS, open_input
from replay.tracker import TRACKERS

if TYPE_CHECKING:  # the replay itself (CasADi, OpenCV) is imported when a command runs
    from replay.config.validate import Overrides, TomlValue
    from replay.runs.result import ReplayRequest, ReplayResult


def parser() -> Parser:
    ap = Parser(prog="stibvs-replay", description=__doc__.splitlines()[0],
                                 epilog=catalogue(POLICIES, TRACKERS, PLANTS, READERS),
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("log", help=f"a log or bag of a registered format ({one_of(READERS)}; "
                    "picked by the file's magic or the folder's layout)")
    ap.add_argument("--policy", help=f"{one_of(POLICIES)} (default: recorded)")
    ap.add_argument("--xi-model", help="xi-model.toml for the certified policy (default: the "
                    "model the log's scenario carries)")
    ap.add_argument("--plant", default="auto",
                    help=f"{', '.join(plant_choices())} (default: auto; closed-loop plants "
                    "come from the plant registry)")
    ap.add_argument("--scenario", help="scenario TOML (needed for real robot bags)")
    add_topic_flags(ap)
    ap.add_argument("--xi-bar", type=float, help="assumed disturbance bound [px]")
    ap.add_argument("--sigma", type=float, help="sigma of (19), in (0, 1)")
    ap.add_argument("--norm", choices=("literal", "squared"), help="norm in L_Q and L_P")
    ap.add_argument("--tracker", choices=TRACKERS.names(), help="VTA")
    goal = ap.add_mutually_exclusive_group()
    goal.add_argument("--desired-from-frame", type=int, metavar="K",
                      help="a bag: s* from the tracker on frame K (negative from the end, "
                      "-1 = the last)")
    goal.add_argument("--desired-from-time", type=float, metavar="T",
                      help="a bag: s* from the frame at T s after the first (negative: "
                      "before the last)")
    ap.add_argument("--depth", choices=("unknown", "known"), help="depth model")
    ap.add_argument("--backend", choices=("fast", "rti", "ipopt"), help="MPC back-end")
    ap.add_argument("--steps", type=int, help="replay only the first N steps")
    ap.add_argument("--cpus", choices=("auto", "1", "2"), default="auto",
                    help="one of our logs on the log plant: 2 reads it (and tracks the "
                    "recorded trigger frames) in a child process, 1 inline; auto: 2 where "
                    "two CPUs are free (default: auto)")
    ap.add_argument("-o", "--output", help="write the replay trace (MCAP, no frames) here")
    ap.add_argument("--force", action="store_true", help="overwrite the output")
    ap.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    ap.add_argument("--expect-reproduce", action="store_true",
                    help="exit 1 unless the replay reproduces the recording")
    return ap


def overrides(args: argparse.Namespace) -> Overrides:
    """The "what if" flags as scenario overrides."""
    trig: dict[str, TomlValue] = {}
    if args.policy:
        from replay.config.scenario import validate_policy

        trig["policy"] = validate_policy(args.policy, "--policy")
    for flag, key in (("xi_bar", "xi_bar"), ("sigma", "sigma"), ("norm", "norm")):
        if getattr(args, flag) is not None:
            trig[key] = getattr(args, flag)
    out: Overrides = {}
    if args.xi_model:
        from replay.config.ximodel import load_xi_model

        out["xi_model"] = load_xi_model(args.xi_model).to_dict()
        trig["xi_model"] = str(args.xi_model)
    if trig:
        out["trigger"] = trig
    mpc = {k: getattr(args, k) for k in ("depth", "backend") if getattr(args, k)}
    if mpc:
        out["mpc"] = mpc
    if args.tracker:
        out["run"] = {"tracker": args.tracker}
    return out


def main(argv: list[str] | None = None) -> int:
    return command("stibvs-replay", parser(), argv, _main)


def request(args: argparse.Namespace) -> ReplayRequest:
    """The flags as the :class:`ReplayRequest` every input format takes."""
    from replay.runs.result import ReplayRequest

    return ReplayRequest(
        overrides=overrides(args), plant=args.plant, output=args.output, force=args.force,
        steps=args.steps, scenario=args.scenario, topics=topic_flags(args),
        desired_from_frame=args.desired_from_frame,
        desired_from_time=args.desired_from_time, cpus=args.cpus)


def _main(args: argparse.Namespace) -> int:
    path = Path(args.log)
    if args.steps is not None and args.steps < 1:
        raise ConfigError("--steps must be >= 1")
    from replay.facts import learn

    check_output_file(args.output)
    req = request(args)
    learn(log=str(path), **({"tracker": args.tracker} if args.tracker else {}))
    fmt, opened = open_input(path)
    learn(input_format=fmt)
    if args.expect_reproduce:
        why = opened.cannot_reproduce(req)
        if why is not None:
            raise ConfigError(f"{path}: --expect-reproduce: {why}")
    bar = ProgressSink(args.steps or opened.steps, f"replaying {path.name}")
    try:
        with stdout_to_stderr(args.json):
            res = opened.replay(req, sinks=(bar,))
    finally:
        bar.close()
    code, error = outcome(res, path, args.expect_reproduce)
    if args.json:
        print_json({**res.to_dict(), "input_format": fmt, "error": error, "exit_code": code})
    elif code != EXIT_NOTHING_TRACKED:
        print_summary(res)
    if error is not None:
        print(f"stibvs-replay: {error}", file=sys.stderr)
    return code


def outcome(res: ReplayResult, path: Path, expect_reproduce: bool) -> tuple[int, str | None]:
    """The exit code of a replay that ran, and its one line when it is not 0."""
    if res.tracked_nothing:
        return EXIT_NOTHING_TRACKED, res.nothing_line()
    if not expect_reproduce or res.reproduced is True:
        return EXIT_OK, None
    if res.reproduced is None:
        return EXIT_FAIL, (f"{path}: --expect-reproduce: no reproduction verdict "
                           f"({res.plant} plant; see the notes)")
    at = res.comparison.diverged_at_step if res.comparison is not None else None
    return EXIT_FAIL, f"{path}: --expect-reproduce: the replay diverged at step {at}"


def print_summary(res: ReplayResult) -> None:
    """The terminal summary table."""
    from rich.console import Console
    from rich.markup import escape
    from rich.table import Table

    r = res.result
    t = Table(title=f"stibvs-replay {res.log}")
    t.add_column("quantity")
    t.add_column("value", justify="right")
    why_na = res.no_verdict or ("a real robot's bag" if res.recorded_policy.startswith(
        "unknown") else "other configuration")
    verdict = {True: "reproduced", False: "DIVERGED", None: f"n/a ({why_na})"}
    rows = [
        ("policy (recorded)", f"{res.policy} ({res.recorded_policy})"),
        ("plant", res.plant),
        ("steps (tracked)", f"{r.steps} ({r.tracked_steps})"),
        ("VTA calls", str(r.vta_calls)),
        ("MPC solves", str(r.mpc_solves)),
        ("reduction vs periodic", f"{100 * r.reduction:.1f} %"),
        ("uncertified triggers", str(r.uncertified)),
        ("VTA total [ms]", f"{r.vta_ms_total:.1f}"),
        ("MPC total [ms]", f"{r.mpc_ms_total:.1f}"),
        ("decode total [ms]", f"{r.decode_ms_total:.1f}"),
        ("reproduction", verdict[res.reproduced]),
    ]
    errs = [f"{x:.3f} {src}" for x, src in ((r.final_error_px_truth, "truth"),
                                              (r.final_error_px_tracked, "tracked"))
            if math.isfinite(x)]
    if errs:
        rows.insert(7, ("final error (RMS) [px]", ", ".join(errs)))
    if res.decoded is not None:
        rows.append(("frames decoded (failed)", f"{res.decoded} ({res.decode_failures})"))
    if res.cpus is not None:
        rows.append(("CPUs", res.cpus.describe()))
    if res.comparison is not None and res.comparison.diverged_at_step is not None:
        rows.append(("diverged at step",
                     f"{res.comparison.diverged_at_step}: {res.comparison.divergence}"))
    if r.events:
        rows.append(("events", ", ".join(f"{k} x{v}" for k, v in r.events.items())))
    if res.output:
        rows.append(("output", res.output))
    for a, b in rows:
        t.add_row(escape(a), escape(b))
    con = Console()
    con.print(t)
    for note in res.notes + r.notes:
        con.print(f"note: {escape(note)}")


if __name__ == "__main__":
    sys.exit(main())
