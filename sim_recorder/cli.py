"""``stibvs-record``: record a scenario with the PyBullet YouBot into one MCAP log.

Exit codes: 0 the log was written; 2 bad input (a scenario that does not validate, an
output that exists without ``--force``); 130 interrupted before the log could be started.
Ctrl-C during a recording finishes a valid, shorter log and exits 0 with a note.
"""

from __future__ import annotations

import argparse
import math
import sys

from rich.console import Console
from rich.markup import escape

from replay.cliutil import EXIT_OK, ProgressSink, guarded, print_json, stdout_to_stderr
from replay.config import Scenario, load_scenario, validate_policy, with_xi_model
from replay.errors import ConfigError


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="stibvs-record", description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", required=True, help="scenario TOML (datasets/scenarios/*.toml)")
    ap.add_argument("--policy", help="periodic, self, self-first, certified or fixed:K "
                    "(default: scenario)")
    ap.add_argument("--xi-model", help="xi-model.toml for the certified policy (default: the "
                    "scenario's trigger.xi_model)")
    ap.add_argument("-o", "--output", required=True, help="output .mcap (written via OUT.partial)")
    ap.add_argument("--steps", type=int, help="number of steps (default: scenario)")
    ap.add_argument("--seed", type=int, help="random seed (default: scenario)")
    ap.add_argument("--tracker", choices=("blobs", "orb"), help="VTA (default: scenario)")
    ap.add_argument("--width", type=int, help="image width [px]; scales focal_px and bounds")
    ap.add_argument("--renderer", choices=("auto", "egl", "tiny"), default="auto")
    ap.add_argument("--image-format", choices=("png", "raw"), default="png")
    ap.add_argument("--force", action="store_true", help="overwrite an existing output")
    ap.add_argument("--json", action="store_true", help="print a JSON summary on stdout")
    return ap


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    return guarded("stibvs-record", lambda: _main(args))


def _main(args: argparse.Namespace) -> int:
    from sim_recorder.record import record

    sc = load_scenario(args.scenario)
    run: dict[str, object] = {}
    for key in ("steps", "seed", "tracker"):
        if getattr(args, key) is not None:
            run[key] = getattr(args, key)
    trig = {"policy": validate_policy(args.policy, "--policy")} if args.policy else {}
    sc = sc.replace(run=run, trigger=trig)
    if args.xi_model:
        sc = with_xi_model(sc, args.xi_model)
    if args.width:
        sc = scaled(sc, args.width)
    bar = ProgressSink(sc.run.steps, f"recording {sc.name} ({sc.trigger.policy})")
    try:
        with stdout_to_stderr(args.json):
            rr = record(sc, args.output, force=args.force, renderer=args.renderer,
                        image_format=args.image_format, sinks=(bar,))
    finally:
        bar.close()
    if args.json:
        print_json(rr.to_dict())
    else:
        r = rr.result
        con = Console()
        con.print(f"wrote {rr.path}: {r.steps} steps, {r.vta_calls} VTA calls, {r.mpc_solves} "
                  f"MPC solves ({100 * r.reduction:.1f} % fewer than periodic), final error "
                  f"{r.final_error_px:.2f} px, renderer {rr.renderer}, {rr.wall_s:.1f} s")
        for note in r.notes:
            con.print(f"note: {escape(note)}")
    return EXIT_OK


def scaled(sc: Scenario, width: int) -> Scenario:
    """The scenario at another resolution, every pixel quantity scaled by ``f = width / W``.

    Features, focal length, bounds, ``xi_bar``, ``eps0``, ``eps_goal``, ``eps_hold`` and the
    feature noise scale with
    ``f``; ``q`` and ``p`` (weights per px^2) with ``1 / f^2``. Then the cost (9a), the
    terminal set (9d) and every term of (19) that decides d are unchanged.
    """
    if not 16 <= width <= sc.camera.width:
        raise ConfigError(f"--width {width}: must be in [16, {sc.camera.width}]")
    f = width / sc.camera.width
    height = round(sc.camera.height * f)
    t, m, tr = sc.target, sc.mpc, sc.trigger
    ub, vb = math.floor((width - 1) / 2), math.floor((height - 1) / 2)
    return sc.replace(
        camera={"width": width, "height": height, "focal_px": sc.camera.focal_px * f},
        target={"desired_features": [x * f for x in t.desired_features],
                "initial_features": [x * f for x in t.initial_features]},
        mpc={"u_bounds": [-ub, ub], "v_bounds": [-vb, vb], "q": m.q / f**2, "p": m.p / f**2},
        trigger={"xi_bar": tr.xi_bar * f, "eps0": tr.eps0 * f, "eps_goal": tr.eps_goal * f,
                 "eps_hold": tr.eps_hold * f},
        noise={"feature_sigma_px": sc.noise.feature_sigma_px * f},
    )


if __name__ == "__main__":
    sys.exit(main())
