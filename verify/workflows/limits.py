"""``python -m verify.workflows.limits LOG... [-o FILE]``: what stands in the way of an
approach-phase certificate on each run (:mod:`verify.analysis.limits`), as Markdown.

Every log needs ground truth (a simulator recording, or a bag trace with a pose topic);
the xi model is the one the log's scenario names (``--xi-model`` overrides it).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from replay.config.ximodel import load_xi_model
from replay.errors import StibvsError
from verify.analysis.limits import (
    goal_modes,
    markdown,
    progress_rows,
    residual_sources,
    tracker_error,
)
from verify.errors import VerifyError
from verify.load import load_history


def report(path: str | Path, xi_model: str | None = None) -> str:
    """The Markdown of one log (module docstring)."""
    inp = load_history(path).input
    model = load_xi_model(xi_model) if xi_model else inp.scenario.xi_model
    if model is None:
        raise VerifyError(f"{path}: its scenario names no xi model; pass --xi-model")
    model = model.scaled(inp.scenario.camera.width)
    sc = inp.scenario
    title = (f"{Path(path).name} (scenario {sc.name}, policy {sc.trigger.policy}, "
             f"depth {sc.mpc.depth})")
    return markdown(title, residual_sources(inp), progress_rows(inp, model), tracker_error(inp),
                    goal_modes(sc, inp.z_star))


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m verify.workflows.limits", description=__doc__)
    ap.add_argument("logs", nargs="+")
    ap.add_argument("--xi-model", help="the xi model (default: the one the scenario names)")
    ap.add_argument("-o", "--output", help="also write the Markdown here")
    a = ap.parse_args(argv)
    try:
        text = "\n".join(report(p, a.xi_model) for p in a.logs)
    except (StibvsError, OSError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    print(text)
    if a.output:
        out = Path(a.output)
        tmp = out.with_suffix(out.suffix + ".partial")
        tmp.write_text(text)
        tmp.replace(out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
