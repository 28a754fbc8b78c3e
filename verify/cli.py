"""``stibvs-verify``: audit logs against the paper's bounds, gate them against a budget,
and write batch reports.

- ``stibvs-verify audit LOG...``: every audit of each log, as a table (or ``--json``).
- ``stibvs-verify gate --budget FILE_OR_NAME LOG... [--junit PATH] [--summary PATH]``.
- ``stibvs-verify report LOG_OR_DIR... -o report/ [--scheduler local-cluster|tcp://H:P]``.
- ``stibvs-verify calibrate LOG... -o xi-model.toml [--holdout LOG...]``: the certified
  policy's disturbance model, with its coverage on held-out logs.
- ``stibvs-verify compare LOG... -o DIR [--platform FILE_OR_NAME]``: the policy comparison table
  and figure (``compare.{csv,md,json,png}``).

A budget, platform or xi model is a file or a built-in name (``ci``, ``laptop``,
``paper``; :mod:`replay.resources`).

Exit codes: 0 every audit passed / every log within budget / the report was written;
1 an audit failed (``audit``) or a budget was exceeded (``gate``); 2 bad input (a missing,
foreign or corrupt log, a budget that does not validate); 130 interrupted.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING

from rich.console import Console
from rich.markup import escape
from rich.table import Table

from replay.cli.common import (
    EXIT_FAIL,
    EXIT_OK,
    Parser,
    catalogue,
    check_output_file,
    command,
    name_or_file,
    print_json,
)
from replay.errors import StibvsError
from replay.facts import learn
from replay.resources import DEFAULT_PLATFORM, resolve
from replay.types import JsonDict
from verify.audits.registry import AUDITS
from verify.audits.result import AuditResult, Verdict

if TYPE_CHECKING:
    from verify.history import AuditInput


def parser() -> Parser:
    ap = Parser(prog="stibvs-verify", description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    a = sub.add_parser("audit", help="run every audit on each log", epilog=catalogue(AUDITS),
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    a.add_argument("logs", nargs="+")
    a.add_argument("--only", action="append", choices=AUDITS.names(), metavar="AUDIT",
                   help=f"run only this audit (repeatable): {', '.join(AUDITS.names())}")
    a.add_argument("--json", action="store_true")
    g = sub.add_parser("gate", help="hold logs against a budget (exit 1 when exceeded)")
    g.add_argument("--budget", required=True,
                   help=name_or_file("budgets", "the budget"))
    g.add_argument("logs", nargs="+")
    g.add_argument("--junit", default="gate-junit.xml", help="JUnit XML output")
    g.add_argument("--summary", default="gate-summary.md", help="Markdown summary output")
    g.add_argument("--json", action="store_true")
    r = sub.add_parser("report", help="web pages (index.html, a page per log), figures, tables")
    r.add_argument("logs", nargs="+", help="logs or folders of logs")
    r.add_argument("-o", "--output", default="report", help="output folder")
    r.add_argument("--scheduler", help="local-cluster, or tcp://HOST:PORT of a Dask scheduler")
    r.add_argument("--json", action="store_true")
    k = sub.add_parser("calibrate", help="fit eps_trk and xi_bar(V) (xi-model.toml)")
    k.add_argument("logs", nargs="+", help="training logs")
    k.add_argument("-o", "--output", required=True, help="the xi-model.toml to write")
    k.add_argument("--holdout", nargs="*", default=[], help="held-out logs (coverage)")
    k.add_argument("--quantile", type=float, default=0.999, help="quantile of the fit")
    k.add_argument("--margin", type=float, default=0.2, help="relative margin on top")
    k.add_argument("--residual", choices=("parts", "norm"),
                   help="xi_bar from its parts (depth error, actuation error, remainder) or one "
                        "fit of ||V|| (default: parts where every log has ground truth)")
    k.add_argument("--eps-trk", choices=("view", "global"),
                   help="the tracker's bound by view (border distance and apparent size "
                        "bins; needs ground truth) or one figure (default: global)")
    k.add_argument("--force", action="store_true", help="overwrite the output")
    k.add_argument("--json", action="store_true")
    a.add_argument("--xi-model", help=name_or_file("xi-models", "audit certified runs "
                   "against this xi model") + " (default: the model the log's scenario carries)")
    c = sub.add_parser("compare", help="policy comparison on the same runs: table and figure")
    c.add_argument("logs", nargs="+")
    c.add_argument("-o", "--output", default="compare", help="output folder")
    c.add_argument("--platform", default=DEFAULT_PLATFORM,
                   help=name_or_file("platforms", "the platform of the energy") +
                   f" (default {DEFAULT_PLATFORM})")
    c.add_argument("--json", action="store_true")
    return ap


def main(argv: list[str] | None = None) -> int:
    def run(args: argparse.Namespace) -> int:
        learn(command=args.cmd)
        fn = {"audit": _audit, "gate": _gate, "report": _report, "compare": _compare,
              "calibrate": _calibrate}[args.cmd]
        return fn(args)

    return command("stibvs-verify", parser(), argv, run)


def print_result(obj: Mapping[str, object], code: int) -> int:
    """The JSON object of a subcommand that ran, with its exit code; returns the code."""
    print_json({**obj, "error": None, "exit_code": code})
    return code


def _audit(args: argparse.Namespace) -> int:
    from replay.engine.summary import run_metric
    from verify.audits.paper import phase_table, run_audits
    from verify.load import load_history

    out: JsonDict = {}
    ok = True
    con = Console(width=150)
    learn(results=out)  # the logs audited so far, also when a later one fails
    for path in args.logs:
        learn(log=str(path))
        ld = load_history(path)
        audits = run_audits(ld.input, args.only)
        audits.update(_certified_audits(ld.input, args.xi_model))
        phases = phase_table(ld.input)
        metric = run_metric(ld.input.records)
        ok = ok and all(a.verdict is Verdict.PASS for a in audits.values())
        out[str(path)] = {"audit_source": ld.audit_source, "truncated_at": ld.truncated_at,
                          "notes": list(ld.notes), "metric": metric.to_dict(),
                          **{n: {"passed": a.passed, "verdict": a.verdict.value,
                                 "summary": a.summary, "numbers": dict(a.numbers),
                                 "source": a.source, "steps": list(a.steps[:50])}
                             for n, a in audits.items()},
                          "phases": {"summary": phases.summary,
                                     "numbers": dict(phases.numbers)}}
        if not args.json:
            t = Table(title=escape(f"{path} (audit features: {ld.audit_source})"))
            for col in ("audit", "verdict", "summary"):
                t.add_column(col)
            for n, a in audits.items():
                shown = a.verdict.value if a.verdict is Verdict.PASS else "[red]FAIL[/red]"
                t.add_row(n, shown, escape(a.summary))
            con.print(t)
            con.print(escape(f"phases (a table, not an audit): {phases.summary}"))
            con.print(escape(f"run metric: {metric.line()}"))
            for note in ld.notes:
                con.print(f"note: {escape(note)}")
    code = EXIT_OK if ok else EXIT_FAIL
    if args.json:
        return print_result(out, code)
    return code


def _certified_audits(inp: AuditInput, xi_model: str | None) -> dict[str, AuditResult]:
    """The certificate audits of a certified run (nothing for the other policies)."""
    from replay.config.ximodel import load_xi_model
    from verify.audits.certificates import policy_audits

    return policy_audits(inp, load_xi_model(resolve("xi-models", xi_model)) if xi_model else None)


def _calibrate(args: argparse.Namespace) -> int:
    from replay.config.ximodel import save_xi_model
    from verify.analysis.calibrate import calibrate, header, parts_line

    check_output_file(args.output)
    if Path(args.output).exists() and not args.force:
        raise StibvsError(f"{args.output}: exists, use --force")
    model, cov = calibrate(args.logs, args.holdout, args.quantile, args.margin,
                           args.residual, args.eps_trk)
    argv = ["calibrate", *map(str, args.logs), "-o", str(args.output)]
    if args.holdout:
        argv += ["--holdout", *map(str, args.holdout)]
    argv += ["--quantile", str(args.quantile), "--margin", str(args.margin)]
    argv += [f"--residual={args.residual}"] if args.residual else []
    argv += [f"--eps-trk={args.eps_trk}"] if args.eps_trk else []
    save_xi_model(model, args.output, header(model, argv, args.logs, cov), force=args.force)
    if args.json:
        return print_result({"model": model.to_dict(), "coverage": cov,
                             "output": str(args.output)}, EXIT_OK)
    con = Console(width=150)
    parts = (f"depth_rel {model.depth_rel:.4g} + twist_error {list(model.twist_error)} + "
             if model.residual == "parts" else "")
    view = f" (by view: {sum(x >= 0 for x in model.eps_view)} bins)" if model.eps_view else ""
    con.print(escape(f"wrote {args.output}: eps_trk {model.eps_trk:.4g} px{view}, xi_bar = "
                     f"{parts}{model.xi0:.4g} + {model.k1:.4g} |V| + {model.k2:.4g} |V|^2 px "
                     f"({model.source}, quantile {model.quantile}, margin {model.margin})"))
    for p, c in cov.items():
        con.print(escape(f"{c['role']} {p} ({c['source']}): {c['inside']:.4%} of "
                         f"{c['checked']} residuals inside, worst excess "
                         f"{c['worst_excess_px']:.3g} px at step {c['worst_step']}"
                         + parts_line(c)))
    return EXIT_OK


def _gate(args: argparse.Namespace) -> int:
    from verify.budget.gate import gate
    from verify.load import load_history

    check_output_file(args.junit, "--junit")
    check_output_file(args.summary, "--summary")
    histories = [(str(p), load_history(p).input) for p in args.logs]
    code = gate(args.budget, histories, args.junit, args.summary)
    text = Path(args.summary).read_text(encoding="utf-8")
    if args.json:
        print_result({"exit": code, "junit": args.junit, "summary": args.summary}, code)
    else:
        print(text)
        print(f"JUnit XML: {args.junit}; summary: {args.summary}")
    return code


def _report(args: argparse.Namespace) -> int:
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn

    from verify.report.build import build_report, json_summary

    bar = Progress(TextColumn("report"), BarColumn(), MofNCompleteColumn(),
                   console=Console(stderr=True), transient=True,
                   disable=not sys.stderr.isatty())
    task = bar.add_task("logs", total=None)

    def progress(done: int, total: int) -> None:
        bar.update(task, completed=done, total=total)

    with bar:
        res = build_report([Path(p) for p in args.logs], Path(args.output), args.scheduler,
                           progress=progress)
    if args.json:
        print_result(json_summary(res), EXIT_OK)
    else:
        print(f"report written: {res.html}")
    return EXIT_OK


def _compare(args: argparse.Namespace) -> int:
    from dataclasses import asdict

    from verify.analysis.compare import compare, markdown

    rows = compare(args.logs, args.output, args.platform)
    if args.json:
        print_result({"rows": [asdict(r) for r in rows], "output": str(args.output)}, EXIT_OK)
    else:
        print(markdown(rows), end="")
        print(f"written: {Path(args.output) / 'compare.md'} (and .csv, .json, .png)")
    return EXIT_OK


if __name__ == "__main__":
    try:
        sys.exit(main())
    except StibvsError as err:  # pragma: no cover - guarded() handles it
        print(f"stibvs-verify: error: {err}", file=sys.stderr)
        sys.exit(2)
