"""The report's index and log pages say, per log, the verdict of the audits that bear on
its policy: a certified run is judged by its certificates (a planted violation fails it),
not by the paper's trigger audits, which are marked as the paper's and shown grey there.

Three short synthetic logs (drawn frames, 25 steps at 160 px): periodic, certified, and
certified with a 30 px disturbance at step 12."""

from __future__ import annotations

import json
import re
from typing import Any

import pytest

from verify.analysis.compare import PAPER_TRIGGER_AUDITS
from verify.report.build import ReportResult, build_report, json_summary

STEPS = 25
DISTURBED_STEP = 12
POLICY_AUDITS = ("certificates", "image_bounds", "hold", "xi_model")


@pytest.fixture(scope="module")
def report(tmp_path_factory: pytest.TempPathFactory, synthetic: Any) -> ReportResult:
    d = tmp_path_factory.mktemp("ilogs")
    sc = synthetic.scenario(STEPS)
    cert = sc.replace(trigger={"policy": "certified"})
    synthetic.write(sc, d / "a-periodic.mcap")
    synthetic.write(cert, d / "b-certified.mcap")
    synthetic.write(cert, d / "c-certified-disturbed.mcap", disturb={DISTURBED_STEP: 30.0})
    return build_report([d], tmp_path_factory.mktemp("ireport") / "report")


def _rows(html: str) -> dict[str, str]:
    """The logs table's rows of ``index.html`` by tag."""
    body = html.split("<table id=\"logs\"", 1)[1].split("</table>", 1)[0]
    return dict(re.findall(r'<tr id="log-([^"]+)">(.*?)</tr>', body))


def _headers(html: str) -> list[str]:
    head = html.split("<table id=\"logs\"", 1)[1].split("</thead>", 1)[0]
    return re.findall(r"<th[^>]*>([^<]*)</th>", head)


def test_verdict_bears_on_the_policy(report: ReportResult) -> None:
    a = {an.policy + ("-disturbed" if "disturbed" in an.path else ""): an
         for an in report.analyses}
    periodic, cert, bad = a["periodic"], a["certified"], a["certified-disturbed"]
    assert set(periodic.verdict) == set(periodic.audits)  # every audit: the paper's policy
    assert not set(PAPER_TRIGGER_AUDITS) & set(cert.verdict)
    assert set(POLICY_AUDITS) <= set(cert.verdict) and "skips" in cert.verdict
    assert set(PAPER_TRIGGER_AUDITS) <= set(cert.audits)  # run, shown, not its verdict
    assert cert.verdict_failed == []
    assert "certificates" in bad.verdict_failed
    assert bad.compare is not None and "certificates" in bad.compare.failed_audits.split()
    js = {log["log"]: log for log in json_summary(report)["logs"]}  # type: ignore[union-attr]
    assert js[report.tags[1]]["verdict_failed"] == []  # type: ignore[index]
    assert "certificates" in js[report.tags[2]]["verdict_failed"]  # type: ignore[index,operator]
    doc = json.loads((report.out_dir / "report.json").read_text())
    assert doc["logs"][2]["verdict_failed"] == bad.verdict_failed


def test_index_columns_and_cells(report: ReportResult) -> None:
    html = report.html.read_text(encoding="utf-8")
    heads = _headers(html)
    assert "verdict" in heads
    for name in PAPER_TRIGGER_AUDITS:
        assert f"{name} (paper)" in heads and name not in heads
    assert {"certificates", "skips", "constraints"} <= set(heads)
    # the paper's audits come after the run's and the policy's own
    assert heads.index("certificates") < heads.index("lemma2 (paper)")
    rows = _rows(html)
    periodic, cert, bad = (rows[t] for t in report.tags)
    assert 'data-v="pass"' in cert and "badge off" in cert  # paper's audits grey
    verdict = re.findall(r'data-v="([^"]*)"', bad)[heads.index("verdict")]
    assert verdict.startswith("FAIL: ") and "certificates" in verdict.split()
    assert "badge off" not in periodic  # every audit bears on a periodic run
    idx = heads.index("certificates")
    cells = re.findall(r"<td[^>]*>.*?</td>", periodic)
    assert cells[idx] == '<td class="t" data-v=""><span class="badge na">n/a</span></td>'
    fails = sum(1 for a in report.analyses if a.verdict_failed)
    assert f"{len(report.analyses)} log(s), {fails} whose verdict failed" in html


def test_log_page_shows_the_verdict(report: ReportResult) -> None:
    page = report.pages[report.tags[2]].read_text(encoding="utf-8")
    assert "verdict: <span title=" in page and re.search(r"FAIL: [a-z_ ]*certificates", page)
    assert "<h3 id='audit-lemma2'><span class=\"badge off\"" in page
    assert "lemma2 (paper)</h3>" in page
