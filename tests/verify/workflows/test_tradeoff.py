"""The trade-off workflow on 2 points with few steps, and the
search for the paper's 405 triggers on one setting."""

from __future__ import annotations

import csv
from pathlib import Path

import pytest

from replay.config.scenario import load_scenario
from verify.errors import VerifyError
from verify.workflows import paper_trigger_search as search
from verify.workflows import tradeoff
from verify.workflows.tradeoff import PAPER, Point, with_margin


def test_margin_rescales_every_figure() -> None:
    m = load_scenario(PAPER).xi_model
    assert m is not None
    m2 = with_margin(m, 1.0)
    f = 2.0 / (1.0 + m.margin)
    for key in ("eps_trk", "xi0", "k1", "k2", "eps_trk_goal", "depth_rel"):
        assert getattr(m2, key) == pytest.approx(getattr(m, key) * f)
    assert m.residual == "parts" and m.depth_rel > 0.0  # the shipped model, from its parts
    assert m2.twist_error == pytest.approx(tuple(x * f for x in m.twist_error))
    viewed = m.model_copy(update={"view_border": (0.0,), "view_size": (0.0, 40.0),
                                  "eps_view": (0.3, -1.0)})
    assert with_margin(viewed, 1.0).eps_view == pytest.approx((0.3 * f, -1.0))
    assert m2.margin == 1.0
    with pytest.raises(VerifyError, match="margin"):
        with_margin(m, -1.0)


def test_two_points_audited_csv_and_figure(tmp_path: Path) -> None:
    pts = [Point("self", 1.12, "synthetic", 320, 25),
           Point("certified", -0.9, "synthetic", 320, 25)]
    rows = tradeoff.sweep_points(pts, scheduler="serial")
    assert [r.policy for r in rows] == ["self", "certified"]
    for r in rows:
        assert r.steps == 25 and r.width == 320 and 1 <= r.vta_calls <= 25
        assert r.verdict in ("held", "violated")
    # (8) is judged against the scenario's xi_bar = 1.12 px: failed exactly when the largest
    # one-step residual exceeds it (with the realisable box and the PnP depths the kinematic
    # plant's transient residual stays below it)
    assert ("assumption" in rows[0].failed_audits) == (rows[0].max_residual_px > 1.12)
    # the paper's model scaled down: the xi_model audit fails exactly when a residual leaves
    # it (on the kinematic plant, with the realisable box and the PnP depths, the residuals
    # are far below the sim's, so a scaled model may still cover them)
    assert ("xi_model" in rows[1].failed_audits) == (rows[1].verdict == "violated")
    out = tradeoff.write_csv(rows, tmp_path / "tradeoff.csv")
    with out.open() as fh:
        got = list(csv.DictReader(fh))
    assert [g["policy"] for g in got] == ["self", "certified"]
    fig = tradeoff.figure(rows, tmp_path / "tradeoff.png")
    assert fig.stat().st_size > 1000


def test_setting_scenario_scales_the_named_parameters() -> None:
    sc = load_scenario(PAPER)
    s = search.Setting(r_scale=10.0, sigma=0.9, B=0.8, eps0_scale=2.0, z_scale=1.25)
    sc2 = search.setting_scenario(sc, s, 1e-3)
    assert sc2.mpc.r_trans == pytest.approx(10 * sc.mpc.r_trans)
    assert sc2.mpc.r_rot == pytest.approx(10 * sc.mpc.r_rot)
    assert (sc2.trigger.sigma, sc2.trigger.B, sc2.trigger.xi_bar) == (0.9, 0.8, 1e-3)
    assert sc2.trigger.eps0 == pytest.approx(2 * sc.trigger.eps0)
    assert sc2.trigger.alpha_ef == pytest.approx(4 * sc.trigger.alpha_ef)
    res, _ = search.run_setting(sc2.replace(run={"steps": 20}), search.Setting(z_scale=1.25),
                                  1e-3)
    assert res.steps == 20


def test_confirm_fault_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    rc = search.main(["--confirm", "10,0.99,1,1,1,0.001", "--plant", "synthetic",
                        "-o", str(blocker / "out")])
    err = capsys.readouterr().err
    assert rc == 2 and err.startswith("error: ") and err.count("\n") == 1 and "file" in err


def test_confirm_records_and_audits_one_setting(tmp_path: Path) -> None:
    sc = load_scenario(PAPER).replace(run={"steps": 15})
    res, aud = search.confirm(sc, search.Setting(r_scale=10.0), 1e-3, "synthetic", 320,
                                tmp_path / "new" / "c.mcap")  # the folder is made
    assert res.steps == 15 and (tmp_path / "new" / "c.mcap").exists()
    assert aud.name == "assumption" and not aud.passed  # transient residuals >> 1e-3 px
    with pytest.raises(VerifyError, match="z_scale"):
        search.confirm(sc, search.Setting(z_scale=1.25), 1e-3, "synthetic", 320,
                         tmp_path / "d.mcap")
