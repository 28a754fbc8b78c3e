"""``stibvs-verify compare LOG... -o DIR``: the policy comparison on the same runs.

One row per log: scenario, policy, steps, VTA calls (= MPC solves), the reduction against
the periodic run of the same scenario in the set (else against one call per step), the
share of certified triggers, the audits that failed (by name; :func:`verdict_audits` says
which count for a policy) and the certificate
violations they count, the final error RMS over the 2n coordinates from the truth (from
the tracked features where the log has no truth, and then said), whether every true
feature stayed inside the image bounds (7) on every step, and the energy on a platform
with its split. Written as ``compare.csv``, ``compare.md`` (the README's table),
``compare.json`` and ``compare.png``: VTA calls against final error for each policy, the
marker showing the audit verdict (filled: every audit passed; cross: one failed).
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from replay.cli.common import json_clean
from verify.audits.certificates import policy_audits
from verify.audits.coverage import fmt
from verify.audits.paper import run_audits
from verify.audits.result import AuditResult
from verify.budget.energy import energy, load_platform
from verify.errors import VerifyError
from verify.history import AuditInput
from verify.load import load_history

ROOT = Path(__file__).resolve().parents[2]
DEFAULT_PLATFORM = ROOT / "datasets" / "platforms" / "arm_board.toml"
#: the figure of an audit result that counts its violated bounds (tracked features)
VIOLATIONS = "violations"


@dataclass(frozen=True)
class CompareRow:
    """One log of the comparison (units in the names)."""

    log: str
    scenario: str
    policy: str
    steps: int
    vta_calls: int
    mpc_solves: int
    reduction: float
    certified_share: float
    failed_audits: str
    violations: str  # "audit:count" for each audit with a `violations` figure
    final_error_px: float
    final_error_source: str
    in_image_every_step: bool | None
    energy_j: float
    energy_vta_j: float
    energy_mpc_j: float
    energy_locomotion_j: float
    energy_other_j: float
    monitor_calls: int = 0  # the event policy's monitor (not VTA calls)
    energy_monitor_j: float = 0.0
    push_step: int = -1  # the scenario's push (disturbance.push_step); -1: none
    push_seen_after: int = -1  # steps from the push to the first trigger at or after it
    push_flagged_by: str = ""  # the verdict audits that flag a step of the push window


def final_error(inp: AuditInput) -> tuple[float, str]:
    """RMS over the 2n coordinates of the last step's error [px] and its source: the
    truth where the log has it, else the audit tracking, else NaN ("none")."""
    goal = np.asarray(inp.scenario.target.desired_features, dtype=float)
    for feats, src in ((inp.truth_features, "truth"), (inp.audit_features, "tracked")):
        if feats is None or len(feats) == 0:
            continue
        ok = np.all(np.isfinite(feats), axis=1)
        if ok[-1]:
            return float(np.sqrt(np.mean((feats[-1] - goal) ** 2))), src
    return float("nan"), "none"


def in_image(inp: AuditInput) -> bool | None:
    """True when every true feature is inside the bounds (7) on every step (None without
    truth); a lost true feature (NaN) counts as outside."""
    if inp.truth_features is None:
        return None
    m = inp.scenario.mpc
    u, v = inp.truth_features[:, 0::2], inp.truth_features[:, 1::2]
    inside = (u >= m.u_bounds[0]) & (u <= m.u_bounds[1]) & (v >= m.v_bounds[0]) & \
        (v <= m.v_bounds[1])
    return bool(np.all(inside))


#: the audits of the paper's trigger (19) and its constants: a certified run does not use
#: them, so they are not part of its verdict (its own certificates are)
PAPER_TRIGGER_AUDITS = ("lemma2", "assumption", "theorem1", "condition19", "void_guarantee")


def verdict_audits(inp: AuditInput, audits: dict[str, AuditResult] | None = None
                   ) -> dict[str, AuditResult]:
    """The audits behind a row's verdict: every audit for the paper's policies; for a
    ``certified`` run its certificate audits (``verify.audits.certificates``) and the paper's
    audits except those of (19) and its constants (:data:`PAPER_TRIGGER_AUDITS`).
    ``audits``: the results of :func:`~verify.audits.paper.run_audits` when already run."""
    audits = run_audits(inp) if audits is None else audits
    mine = policy_audits(inp)
    if not mine:
        return audits
    kept = {n: a for n, a in audits.items() if n not in PAPER_TRIGGER_AUDITS}
    return {**kept, **mine}


def push_reaction(inp: AuditInput, audits: dict[str, AuditResult]) -> tuple[int, int, str]:
    """(push step, steps until the next trigger saw it, the audits flagging a step in the
    window from the push to that trigger plus one interval) for a scenario with a push,
    else (-1, -1, "")."""
    dist = inp.scenario.disturbance
    k_p = dist.push_step
    if k_p < 0 or k_p >= len(inp.records):
        return -1, -1, ""
    seen = next((k for k in range(k_p, len(inp.records)) if inp.records[k].triggered), -1)
    after = seen - k_p if seen >= 0 else -1
    hi = (seen if seen >= 0 else len(inp.records)) + dist.push_steps + inp.scenario.mpc.horizon
    flagged = sorted(n for n, a in audits.items() if not a.passed
                     and any(k_p <= k <= hi for k in a.steps))
    return k_p, after, " ".join(flagged)


def compare_row(path: str | Path, platform: str | Path | None = None) -> CompareRow:
    """The comparison row of one log (no reduction yet: see :func:`compare`)."""
    return input_row(load_history(path).input, path, platform)


def input_row(inp: AuditInput, path: str | Path, platform: str | Path | None = None,
              audits: dict[str, AuditResult] | None = None) -> CompareRow:
    """:func:`compare_row` of a log already read (``inp``; ``audits``: its
    :func:`~verify.audits.paper.run_audits` results when already run), as the report does."""
    audits = verdict_audits(inp, audits)
    recs = inp.records
    vta = sum(1 for r in recs if r.triggered)
    unc = sum(1 for r in recs if r.triggered and r.decision is not None
              and not r.decision.certified)
    failed = sorted(n for n, a in audits.items() if not a.passed)
    en = energy(recs, load_platform(platform or DEFAULT_PLATFORM), inp.scenario.mpc.dt)
    b = en.breakdown
    err, src = final_error(inp)
    push = push_reaction(inp, audits)
    return CompareRow(
        log=str(path), scenario=inp.scenario.name,
        policy=inp.meta.get("policy") or inp.scenario.trigger.policy, steps=len(recs),
        vta_calls=vta, mpc_solves=sum(1 for r in recs if r.plan is not None),
        reduction=float("nan"), certified_share=1.0 - unc / vta if vta else float("nan"),
        failed_audits=" ".join(failed),
        violations=" ".join(f"{n}:{int(a.numbers[VIOLATIONS])}" for n, a in audits.items()
                            if math.isfinite(a.numbers.get(VIOLATIONS, math.nan))),
        final_error_px=err, final_error_source=src, in_image_every_step=in_image(inp),
        energy_j=float(sum(b.values())), energy_vta_j=b.get("vta", 0.0),
        energy_mpc_j=b.get("mpc", 0.0), energy_locomotion_j=b.get("locomotion", 0.0),
        energy_other_j=b.get("idle", 0.0) + b.get("camera", 0.0), push_step=push[0],
        push_seen_after=push[1], push_flagged_by=push[2],
        monitor_calls=sum(1 for r in recs if r.monitor is not None),
        energy_monitor_j=b.get("monitor", 0.0))


def with_reductions(rows: Sequence[CompareRow]) -> list[CompareRow]:
    """Each row's reduction against the periodic run of its scenario in ``rows`` (the
    one with the most steps), else against one VTA call per step."""
    periodic: dict[str, tuple[int, int]] = {}
    for r in rows:
        if r.policy == "periodic" and r.steps >= periodic.get(r.scenario, (0, 0))[0]:
            periodic[r.scenario] = (r.steps, r.vta_calls)
    out = []
    for r in rows:
        base = periodic.get(r.scenario, (r.steps, r.steps))[1]
        red = 1.0 - r.vta_calls / base if base else float("nan")
        out.append(CompareRow(**{**asdict(r), "reduction": red}))
    return out


def markdown(rows: Sequence[CompareRow]) -> str:
    """The comparison as a Markdown table (the README's)."""
    head = ("| scenario | policy | VTA calls / steps | reduction | certified | failed audits "
            "| violations | final error [px] | in image (7) | energy [J] (VTA / MPC / loco) "
            "| push seen after [steps] (flagged by) |\n"
            "|---|---|---|---|---|---|---|---|---|---|---|\n")
    lines = []
    for r in rows:
        img = {True: "yes", False: "**no**", None: "n/a"}[r.in_image_every_step]
        mon = f" (+{r.monitor_calls} monitor, {r.energy_monitor_j:.1f} J)" if r.monitor_calls \
            else ""
        push = "-" if r.push_step < 0 else (
            f"{r.push_seen_after if r.push_seen_after >= 0 else 'never'} "
            f"({r.push_flagged_by or 'no audit'})")
        lines.append(
            f"| {r.scenario} | {r.policy} | {r.vta_calls} / {r.steps}{mon} | "
            f"{fmt(100 * r.reduction, '.1f', ' %')} | "
            f"{fmt(100 * r.certified_share, '.1f', ' %')} | "
            f"{r.failed_audits or 'none'} | {r.violations or '-'} | {fmt(r.final_error_px, '.3f')} "
            f"({r.final_error_source}) | {img} | {r.energy_j:.0f} ({r.energy_vta_j:.1f} / "
            f"{r.energy_mpc_j:.1f} / {r.energy_locomotion_j:.0f}) | {push} |")
    return head + "\n".join(lines) + "\n"


def figure(rows: Sequence[CompareRow], path: Path) -> None:
    """VTA calls against final error, one colour per policy, marker = audit verdict."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.5))
    policies = sorted({r.policy for r in rows})
    colours = {p: f"C{i}" for i, p in enumerate(policies)}
    for r in rows:
        ok = not r.failed_audits
        ax.scatter(r.vta_calls, max(r.final_error_px, 1e-3), c=colours[r.policy],
                   marker="o" if ok else "x", s=60 if ok else 80)
    for p in policies:
        ax.scatter([], [], c=colours[p], marker="s", label=p)
    ax.scatter([], [], c="k", marker="o", label="every audit passed")
    ax.scatter([], [], c="k", marker="x", label="an audit failed")
    ax.set_xlabel("VTA calls (= MPC solves)")
    ax.set_ylabel("final error, RMS over 2n coordinates [px]")
    ax.set_yscale("log")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    fig.tight_layout()
    tmp = path.with_suffix(".tmp.png")
    fig.savefig(tmp, dpi=120)
    plt.close(fig)
    os.replace(tmp, path)


def compare(logs: Sequence[str | Path], out_dir: str | Path,
            platform: str | Path | None = None) -> list[CompareRow]:
    """Compare ``logs`` and write ``out_dir/compare.{csv,md,json,png}``."""
    if not logs:
        raise VerifyError("compare: no logs given")
    return write_compare([compare_row(p, platform) for p in logs], out_dir)


def write_compare(rows: Sequence[CompareRow], out_dir: str | Path) -> list[CompareRow]:
    """The rows with their reductions (:func:`with_reductions`), written as
    ``out_dir/compare.{csv,md,json,png}``: what ``stibvs-verify compare`` and the report's
    comparison sections write."""
    rows = with_reductions(rows)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    import pandas as pd

    pd.DataFrame([asdict(r) for r in rows]).to_csv(out / "compare.csv", index=False)
    (out / "compare.md").write_text(markdown(rows), encoding="utf-8")
    (out / "compare.json").write_text(
        json.dumps(json_clean([asdict(r) for r in rows]), indent=1, sort_keys=True),
        encoding="utf-8")
    figure(rows, out / "compare.png")
    return rows
