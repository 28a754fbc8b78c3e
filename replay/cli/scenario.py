"""``stibvs-scenario from-bag BAG --topic-map MAP -o scenario.toml``: a scenario written
from a real robot's bag for the user to edit: the bag's camera (the template's pixel
quantities mapped to it), s* from the tracker on a frame (``--desired-from-frame``, default
-1, the last), s(0) from the first frame, z* by PnP for a marker of known size, ``mpc.dt``
from the median spacing of the frames' stamps, the controller part from a template
(``--scenario``, default ``replay/config/scenario_template.toml``).

Exit codes: 0 written, 2 bad input (or an existing output without ``--force``), 3 the goal
frame tracked nothing.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import numpy as np

from replay.cli.common import (
    EXIT_OK,
    Parser,
    add_topic_flags,
    check_output_file,
    command,
    topic_flags,
)
from replay.config.validate import Overrides, dump_toml
from replay.errors import ConfigError
from replay.plants.bags import BagOptions, GoalOptions, setup_bag
from replay.plants.bags.reader import Stream, bag_path


def parser() -> Parser:
    ap = Parser(prog="stibvs-scenario", description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="command", required=True)
    fb = sub.add_parser("from-bag", help="write a scenario from a bag")
    fb.add_argument("bag")
    fb.add_argument("-o", "--output", required=True, help="the scenario TOML to write")
    add_topic_flags(fb)
    fb.add_argument("--scenario",
                    help="the template (default: replay/config/scenario_template.toml)")
    fb.add_argument("--tracker", choices=("blobs", "aruco", "apriltag"))
    goal = fb.add_mutually_exclusive_group()
    goal.add_argument("--desired-from-frame", type=int, metavar="K")
    goal.add_argument("--desired-from-time", type=float, metavar="T")
    fb.add_argument("--force", action="store_true")
    return ap


def stamps_dt(path: Path, topic: str) -> float | None:
    """The median spacing of the frames' stamps [s], None with fewer than two frames."""
    st = Stream[object](path, "image_topic", topic)  # the stamps only
    try:
        t: list[int] = []
        while (item := st.next()) is not None:
            t.append(item[0])
    finally:
        st.close()
    d = np.diff(np.asarray(t, dtype=np.int64))
    d = d[d > 0]
    return float(np.median(d.astype(np.float64))) / 1e9 if d.size else None


def from_bag(args: argparse.Namespace) -> Path:
    """Write the scenario (see the module docstring); returns its path."""
    check_output_file(args.output)
    out = Path(args.output)
    if out.exists() and not args.force:
        raise ConfigError(f"{out}: exists, not overwriting (use --force)")
    frame = -1 if args.desired_from_frame is None and args.desired_from_time is None else \
        args.desired_from_frame
    opts = BagOptions(scenario=args.scenario,
                      topics=topic_flags(args),
                      goal=GoalOptions(frame, args.desired_from_time))
    overrides: Overrides = {"run": {"tracker": args.tracker}} if args.tracker \
        else {}
    st = setup_bag(args.bag, opts, overrides)
    sc = st.scenario
    dt = stamps_dt(bag_path(args.bag), st.topic)
    if dt is not None:
        sc = sc.replace(mpc={"dt": round(dt, 6)})
    d = sc.to_dict()
    d["name"] = Path(args.output).stem
    d["description"] = f"written by stibvs-scenario from-bag {args.bag}: edit before use"
    text = "".join(f"# {n}\n" for n in st.notes) + dump_toml(d)
    tmp = out.with_name(out.name + ".partial")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, out)
    return out


def main(argv: list[str] | None = None) -> int:
    def run(args: argparse.Namespace) -> int:
        print(from_bag(args))
        return EXIT_OK

    return command("stibvs-scenario", parser(), argv, run)


if __name__ == "__main__":
    sys.exit(main())
