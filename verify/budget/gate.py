"""The budget gate: audit each history, measure it, and hold it against a budget.

``gate`` returns 0 when every criterion of every log is within the budget, 1 when one is
exceeded, and writes a JUnit XML file (one ``<testsuite>``, one ``<testcase
classname=LOG name=CRITERION>`` per log and criterion, a ``<failure>`` for an exceeded
budget) and a Markdown summary. Bad input raises ``VerifyError`` (the CLI's exit 2).

Relative times are divided by the calibration of the machine that made them: the one
the log's metadata carries (:func:`replay.log.provenance.logged_calibration`), else,
for a log made before calibrations were stored, the one measured when the gate runs.
Both outputs name, per criterion, which calibration was used.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from collections.abc import Mapping, Sequence
from pathlib import Path

from replay.log.provenance import calibrate, logged_calibration
from verify.audits.coverage import fmt
from verify.audits.paper import phase_table, run_audits
from verify.audits.result import AuditResult, PhaseTable
from verify.budget.budgets import Budget, Criterion, evaluate, load_budget
from verify.budget.energy import EnergyResult, compute_stats, energy, load_platform
from verify.history import AuditInput


def summary_numbers(
    audits: Mapping[str, AuditResult], stats: Mapping[str, float], en: EnergyResult,
    phases: PhaseTable,
) -> dict[str, float]:
    """The numbers a budget limits: compute statistics (counts, [ms]), energy [J],
    reduction vs periodic, final error [px], Lemma 2 (12) and (8) violations (tracked)."""
    out = dict(stats)
    out["energy_j"] = en.total_j
    out["reduction"] = phases.numbers["reduction"]
    con = audits["constraints"].numbers
    out["final_error_px_tracked"] = con["final_error_px_tracked"]
    out["final_error_px_truth"] = con.get("final_error_px_truth", float("nan"))
    out["lemma2_violations"] = audits["lemma2"].numbers["violations"]
    out["assumption_violations"] = audits["assumption"].numbers["count_over"]
    return out


def calibration_for(meta: Mapping[str, str],
                    gate_cal: Mapping[str, float]) -> tuple[dict[str, float], str]:
    """The calibration a log's times are divided by, and how the outputs name it: the
    log's own (the recording machine's), else ``gate_cal`` (this machine's, now)."""
    cal = logged_calibration(meta)
    if cal is not None:
        return cal, f"log's (median {cal['median_ms']:.3g} ms)"
    median = gate_cal["median_ms"]
    return dict(gate_cal), f"gate machine's (median {median:.3g} ms; the log has none)"


def write_junit(path: str | Path, budget: Budget, crits: Sequence[Criterion],
                calibration: Mapping[str, float]) -> None:
    """JUnit XML: one testsuite, one testcase per (log, criterion); ``calibration`` is the
    gate machine's (each relative time names its own in its output)."""
    fails = sum(1 for c in crits if not c.passed)
    suite = ET.Element("testsuite", name=f"stibvs-gate[{budget.name}]", tests=str(len(crits)),
                       failures=str(fails), errors="0", skipped="0")
    props = ET.SubElement(suite, "properties")
    for k, v in calibration.items():
        ET.SubElement(props, "property", name=f"calibration_{k}", value=f"{v:.6g}")
    for c in crits:
        case = ET.SubElement(suite, "testcase", classname=c.log, name=c.name, time="0")
        if c.calibration:
            ET.SubElement(ET.SubElement(case, "properties"), "property", name="calibration",
                          value=c.calibration)
        if c.passed:
            ET.SubElement(case, "system-out").text = c.message
        else:
            ET.SubElement(case, "failure", message=c.message, type="budget").text = (
                f"{c.log}: {c.name} = {fmt(c.value, '.6g')}, limit {c.limit:.6g}: "
                f"{c.message}")
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    ET.ElementTree(suite).write(p, encoding="utf-8", xml_declaration=True)


def markdown(budget: Budget, crits: Sequence[Criterion], calibration: Mapping[str, float],
             audits: Mapping[str, Mapping[str, AuditResult]]) -> str:
    """The Markdown summary: the criteria table, then each log's audit verdicts."""
    fails = sum(1 for c in crits if not c.passed)
    lines = [f"# Budget gate: {budget.name}", "",
             f"{len(crits) - fails} of {len(crits)} criteria within budget "
             f"({'PASS' if not fails else 'FAIL'}).", "",
             f"Calibration of the gate machine [ms]: median {calibration['median_ms']:.3g}, "
             f"min {calibration['min_ms']:.3g}, max {calibration['max_ms']:.3g} over "
             f"{int(calibration['reps'])} runs. Relative times (x calibration) are divided "
             "by the calibration named in their row: the log's (measured by the machine "
             "that recorded it), else the gate machine's.", "",
             "| log | criterion | value | limit | calibration | result |",
             "|---|---|---|---|---|---|"]
    for c in crits:
        lim = "none" if c.limit == -1 else f"{c.limit:.4g}"
        res = "pass" if c.passed else f"**FAIL**: {c.message}"
        lines.append(f"| {c.log} | {c.name} | {fmt(c.value, '.4g')} | {lim} | "
                     f"{c.calibration or '-'} | {res} |")
    for log, by_name in audits.items():
        lines += ["", f"## {log}", "", "| audit | verdict | summary |", "|---|---|---|"]
        lines += [f"| {a.name} | {a.verdict.value} | {a.summary} |"
                  for a in by_name.values()]
    return "\n".join(lines) + "\n"


def gate(
    budget_path: str | Path,
    histories: Sequence[tuple[str, AuditInput]],
    junit_path: str | Path,
    summary_path: str | Path,
) -> int:
    """Gate each ``(name, history)`` against the budget: 0 within budget, 1 exceeded."""
    budget = load_budget(budget_path)
    platform = load_platform(budget.platform)
    cal = calibrate()
    crits: list[Criterion] = []
    all_audits: dict[str, dict[str, AuditResult]] = {}
    for name, inp in histories:
        audits = run_audits(inp)
        en = energy(inp.records, platform, inp.scenario.mpc.dt)
        nums = summary_numbers(audits, compute_stats(inp.records), en, phase_table(inp))
        log_cal, which = calibration_for(inp.meta, cal)
        crits.extend(evaluate(budget, name, nums, log_cal["median_ms"], which))
        all_audits[name] = audits
    write_junit(junit_path, budget, crits, cal)
    sp = Path(summary_path)
    sp.parent.mkdir(parents=True, exist_ok=True)
    sp.write_text(markdown(budget, crits, cal, all_audits), encoding="utf-8")
    return 0 if all(c.passed for c in crits) else 1
