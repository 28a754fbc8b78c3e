"""The report opened in a real browser: headless Chromium (Debian's ``chromium``, installed
by ``make venv``) driven by Playwright through ``executable_path`` (Playwright's own
browser download is never used). Fails, not skips, when no browser can start.

Three short synthetic logs (drawn frames, 25 steps): periodic, self, and self with a
planted 30 px disturbance at step 12 (a Lemma 2 violation). Checks: no console errors,
every figure renders (the policy comparison's table and figure too), sorting, filtering,
a violation's link lands on its interval's row, and the folder works when copied
elsewhere. Saves the README's screenshots."""

from __future__ import annotations

import os
import shutil
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from verify.report.build import ReportResult, build_report

ROOT = Path(__file__).resolve().parents[3]
CHROMIUM = Path(os.environ.get("STIBVS_CHROMIUM", "/usr/bin/chromium"))
# The README's screenshots: written into docs/figures/ when STIBVS_SCREENSHOTS=1 (to
# refresh them: STIBVS_SCREENSHOTS=1 make pytest), else into the test's temporary folder,
# so an ordinary run leaves the working tree clean.
SHOTS_IN_DOCS = os.environ.get("STIBVS_SCREENSHOTS") == "1"


@pytest.fixture(scope="module")
def shots(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = ROOT / "docs" / "figures" if SHOTS_IN_DOCS else tmp_path_factory.mktemp("shots")
    out.mkdir(parents=True, exist_ok=True)
    return out
STEPS = 25
DISTURBED_STEP = 12


@pytest.fixture(scope="module")
def report(tmp_path_factory: pytest.TempPathFactory, synthetic: Any) -> ReportResult:
    d = tmp_path_factory.mktemp("blogs")
    sc = synthetic.scenario(STEPS)
    synthetic.write(sc, d / "a-periodic.mcap")
    synthetic.write(sc.replace(trigger={"policy": "self"}), d / "b-self.mcap")
    synthetic.write(sc.replace(trigger={"policy": "self"}), d / "c-self-disturbed.mcap",
                    disturb={DISTURBED_STEP: 30.0})
    return build_report([d], tmp_path_factory.mktemp("report") / "report")


@pytest.fixture(scope="module")
def browser() -> Iterator[Any]:
    from playwright.sync_api import Error, sync_playwright

    with sync_playwright() as pw:
        try:
            b = pw.chromium.launch(executable_path=str(CHROMIUM), args=["--no-sandbox"])
        except Error as err:
            pytest.fail(f"no browser can start ({CHROMIUM}): {err}; `make venv` installs "
                        "Debian's chromium", pytrace=False)
        yield b
        b.close()


class Page:
    """A page with its console errors, page errors and failed requests recorded."""

    def __init__(self, browser: Any, path: Path) -> None:
        self.errors: list[str] = []
        self.requests: list[str] = []
        self.page = browser.new_page(viewport={"width": 1280, "height": 900})
        self.page.on("console", lambda m: m.type == "error" and self.errors.append(m.text))
        self.page.on("pageerror", lambda e: self.errors.append(str(e)))
        self.page.on("requestfailed", lambda r: self.errors.append("failed: " + r.url))
        self.page.on("request", lambda r: self.requests.append(r.url))
        self.page.goto(path.as_uri())

    def render_all(self) -> int:
        """Scroll to every figure, wait until plotly drew it; check each drew an svg with
        marks and each image decoded. Returns the number of figures."""
        pg = self.page
        figs = pg.locator("figure.fig[data-src]")
        for i in range(figs.count()):
            fig = figs.nth(i)
            fig.scroll_into_view_if_needed()
            fig.locator(".plot .main-svg").first.wait_for(timeout=15_000)
            pg.wait_for_function("el => el.getAttribute('data-state') === 'done'",
                                 arg=fig.element_handle(), timeout=15_000)
            box = fig.locator(".plot").bounding_box()
            assert box is not None and box["width"] > 100 and box["height"] > 100
            marks = fig.locator(".plot .main-svg path, .plot canvas").count()
            assert marks > 5, f"figure {i} drew nothing"
        imgs = pg.locator("img")
        for i in range(imgs.count()):
            img = imgs.nth(i)
            img.scroll_into_view_if_needed()
            pg.wait_for_function("el => el.complete", arg=img.element_handle())
            assert img.evaluate("el => el.naturalWidth") > 0, img.get_attribute("src")
        return int(figs.count())

    def column(self, header: str) -> list[str]:
        idx = self.page.locator("#logs thead th").all_inner_texts().index(header)
        return self.page.eval_on_selector_all(
            "#logs tbody tr:not([hidden])", f"rows => rows.map(r => r.cells[{idx}].dataset.v)")


def test_index_loads_and_every_figure_renders(report: ReportResult, browser: Any,
                                              shots: Path) -> None:
    p = Page(browser, report.html)
    assert p.page.locator("#logs tbody tr").count() == 3
    assert p.page.locator(".badge.fail").count() >= 1  # the disturbed log's Lemma 2
    assert p.render_all() == 4  # Fig. 4, 5, 6 of the scenario, energy
    # the policy comparison of `stibvs-verify compare`: its table and its figure (decoded
    # by render_all with every image)
    cmp = p.page.locator("h3", has_text="Policy comparison")
    assert cmp.count() == 1
    rows = p.page.locator("table[id^=cmp-] tbody tr")
    assert rows.count() == 3
    assert sorted(rows.locator("td:nth-child(2)").all_inner_texts()) == \
        ["periodic", "self", "self"]
    img = p.page.locator("figure.compare img")
    assert img.count() == 1 and img.evaluate("el => el.naturalWidth") > 300
    assert p.errors == []
    p.page.evaluate("window.scrollTo(0, 0)")
    p.page.screenshot(path=str(shots / "report_index.png"), full_page=True)
    assert (shots / "report_index.png").stat().st_size > 10_000
    p.page.close()


def test_log_page_figures_and_thumbnails(report: ReportResult, browser: Any,
                                         shots: Path) -> None:
    p = Page(browser, report.pages[report.tags[2]])
    assert p.render_all() == 5
    assert p.page.locator("img.thumb").count() >= 2  # gallery and table
    assert p.errors == []
    p.page.evaluate("window.scrollTo(0, 0)")
    p.page.set_viewport_size({"width": 1280, "height": 1500})
    p.page.screenshot(path=str(shots / "report_log.png"))
    assert (shots / "report_log.png").stat().st_size > 10_000
    p.page.close()


def test_sorting_reorders_rows(report: ReportResult, browser: Any) -> None:
    p = Page(browser, report.html)
    before = p.column("log")
    p.page.locator("#logs thead th", has_text="VTA calls").click()
    calls = [float(v) for v in p.column("VTA calls")]
    assert calls == sorted(calls) and calls[0] < calls[-1]
    assert p.column("log") != before  # periodic (most calls) came first, now last
    p.page.locator("#logs thead th", has_text="VTA calls").click()
    assert [float(v) for v in p.column("VTA calls")] == sorted(calls, reverse=True)
    p.page.locator("#logs thead th", has_text="policy").click()
    assert p.column("policy") == sorted(p.column("policy"))
    assert p.errors == []
    p.page.close()


def test_filter_hides_rows(report: ReportResult, browser: Any) -> None:
    p = Page(browser, report.html)
    box = p.page.locator("input[data-filter=logs]")
    box.fill("periodic")
    assert p.column("policy") == ["periodic"]
    assert p.page.locator("#logs tbody tr[hidden]").count() == 2
    assert p.page.locator("#logs-count").inner_text() == "1 of 3 shown"
    box.fill("self disturbed")
    assert [v.endswith("disturbed") for v in p.column("log")] == [True]
    box.fill("")
    assert p.page.locator("#logs tbody tr:not([hidden])").count() == 3
    p.page.close()


def test_violation_link_lands_on_its_interval_row(report: ReportResult, browser: Any) -> None:
    p = Page(browser, report.pages[report.tags[2]])
    ours = {(int(r["k_i"]), int(r["d_i"])) for r in report.analyses[2].intervals}
    links = p.page.locator("#audit-lemma2 ~ p.viol").first.locator("a.viol")
    assert links.count() >= 1
    landed = []
    for i in range(links.count()):
        link = links.nth(i)
        step = int(link.get_attribute("data-step") or -1)
        link.click()
        p.page.wait_for_function(f"location.hash === {link.get_attribute('href')!r}")
        row = p.page.locator("tr:target")
        assert row.count() == 1
        cells = row.locator("td").all_inner_texts()
        k_i, d_i = int(cells[0]), int(cells[2])  # columns k_i, t, d_i
        assert (k_i, d_i) in ours and k_i <= step < k_i + d_i  # the interval holding it
        box = row.bounding_box()
        assert box is not None and 0 <= box["y"] < 900  # scrolled into view
        landed.append((k_i, d_i))
    # the planted disturbance: its interval is among the violations linked
    assert any(k <= DISTURBED_STEP < k + d for k, d in landed)
    assert p.errors == []
    p.page.close()


def test_works_from_a_copied_folder(report: ReportResult, browser: Any,
                                    tmp_path: Path) -> None:
    copy = tmp_path / "elsewhere" / "report"
    shutil.copytree(report.out_dir, copy)
    moved = report.out_dir.with_name("moved-away")
    report.out_dir.rename(moved)  # the original is gone while the copy is viewed
    try:
        for page in (copy / "index.html", copy / "logs" / f"{report.tags[0]}.html"):
            p = Page(browser, page)
            assert p.render_all() > 0
            p.page.locator("a[href$='index.html'], a[href^='logs/']").first.click()
            p.page.wait_for_load_state()
            assert p.page.url.startswith(copy.as_uri())
            assert p.errors == []
            assert all(u.startswith(copy.as_uri()) for u in p.requests), p.requests
            p.page.close()
    finally:
        moved.rename(report.out_dir)
