"""``stibvs-record``: record a scenario with the PyBullet YouBot into one MCAP log.

``--reach`` writes no log: it prints how close the arm can bring the camera to the
scenario's s* (:mod:`sim_recorder.reach`).

Exit codes: 0 the log was written (or the reach measured); 2 bad input (a scenario that
does not validate, an output that exists without ``--force``); 130 interrupted before the
log could be started.
Ctrl-C during a recording finishes a valid, shorter log and exits 0 with a note.
"""

from __future__ import annotations

import argparse
import sys

from rich.console import Console
from rich.markup import escape

from replay.cli.common import (
    EXIT_OK,
    Parser,
    ProgressSink,
    catalogue,
    check_output_file,
    command,
    name_or_file,
    one_of,
    print_json,
    stdout_to_stderr,
)
from replay.config.scenario import (
    Scenario,
    load_scenario,
    scaled,
    validate_policy,
    with_xi_model,
)
from replay.config.validate import TomlValue
from replay.policy import POLICIES
from replay.resources import resolve
from replay.tracker import TRACKERS


def parser() -> Parser:
    ap = Parser(prog="stibvs-record", description=__doc__.splitlines()[0],
                                 epilog=catalogue(POLICIES, TRACKERS),
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenario", required=True, help=name_or_file("scenarios", "the scenario"))
    ap.add_argument("--policy", help=f"{one_of(POLICIES)} (default: scenario)")
    ap.add_argument("--xi-model", help=name_or_file("xi-models", "the certified policy's xi "
                    "model") + " (default: the scenario's trigger.xi_model)")
    what = ap.add_mutually_exclusive_group(required=True)
    what.add_argument("-o", "--output", help="output .mcap (written via OUT.partial)")
    what.add_argument("--reach", action="store_true",
                      help="record nothing: print the smallest image error to s* the arm can "
                           "reach within its joint limits (least squares over the joints)")
    ap.add_argument("--steps", type=int, help="number of steps (default: scenario)")
    ap.add_argument("--seed", type=int, help="random seed (default: scenario)")
    ap.add_argument("--tracker", choices=TRACKERS.names(), help="VTA (default: scenario)")
    ap.add_argument("--width", type=int, help="image width [px]; scales focal_px and bounds")
    ap.add_argument("--renderer", choices=("auto", "egl", "tiny"), default="auto")
    ap.add_argument("--image-format", choices=("mono8", "png", "raw"), default="mono8",
                    help="frames as raw mono8 in zstd chunks (default: what the trackers "
                    "use, fastest to replay), lossless colour PNG, or raw bgr8")
    ap.add_argument("--force", action="store_true", help="overwrite an existing output")
    ap.add_argument("--json", action="store_true", help="print a JSON summary on stdout")
    return ap


def main(argv: list[str] | None = None) -> int:
    return command("stibvs-record", parser(), argv, _main)


def _main(args: argparse.Namespace) -> int:
    from sim_recorder.record import record

    if not args.reach:
        check_output_file(args.output)
    sc = load_scenario(resolve("scenarios", args.scenario))
    run: dict[str, TomlValue] = {}
    for key in ("steps", "seed", "tracker"):
        if getattr(args, key) is not None:
            run[key] = getattr(args, key)
    trig = {"policy": validate_policy(args.policy, "--policy")} if args.policy else {}
    sc = sc.replace(run=run, trigger=trig)
    if args.xi_model:
        sc = with_xi_model(sc, args.xi_model)
    if args.width:
        sc = scaled(sc, args.width)
    if args.reach:
        return _reach(sc, args)
    bar = ProgressSink(sc.run.steps, f"recording {sc.name} ({sc.trigger.policy})")
    try:
        with stdout_to_stderr(args.json):
            rr = record(sc, args.output, force=args.force, renderer=args.renderer,
                        image_format=args.image_format, sinks=(bar,))
    finally:
        bar.close()
    if args.json:
        print_json({**rr.to_dict(), "error": None, "exit_code": EXIT_OK})
    else:
        r = rr.result
        con = Console()
        con.print(f"wrote {rr.path}: {r.steps} steps, {r.vta_calls} VTA calls, {r.mpc_solves} "
                  f"MPC solves ({100 * r.reduction:.1f} % fewer than periodic), final error "
                  f"{r.final_error_px_truth:.2f} px (truth), renderer {rr.renderer}, "
                  f"{rr.wall_s:.1f} s")
        con.print(r.metric.line())
        for note in r.notes:
            con.print(f"note: {escape(note)}")
    return EXIT_OK


def _reach(sc: Scenario, args: argparse.Namespace) -> int:
    """``--reach``: the closest the arm gets to s* (:func:`closest_reachable`)."""
    from sim_recorder import SimPlant
    from sim_recorder.reach import closest_reachable

    with stdout_to_stderr(args.json), SimPlant(sc, renderer=args.renderer) as plant:
        got = closest_reachable(plant, sc)
    if args.json:
        print_json({"scenario": sc.name, **got.to_dict(), "error": None, "exit_code": EXIT_OK})
    else:
        Console().print(f"{sc.name}: {got.line()}")
    return EXIT_OK


if __name__ == "__main__":
    sys.exit(main())
