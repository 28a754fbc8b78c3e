"""The limits of an approach certificate (verify.analysis.limits) on constructed histories whose
disturbances, tracker offsets and plans are known."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from replay.config.ximodel import XiModel
from verify.analysis.limits import markdown, progress_rows, residual_sources, tracker_error
from verify.errors import VerifyError
from verify.history import make_input


def test_residual_sources_see_a_planted_disturbance_in_every_column(build: Any) -> None:
    inp = build(noise_px=0.0, disturb={k: 0.7 for k in range(40)}, steps=40)
    rows = residual_sources(inp)
    assert sum(r.n for r in rows) == 39
    for r in rows:  # model depths = true depths = z*, achieved = commanded: all 0.7 px
        assert r.model_p99_px == pytest.approx(0.7, abs=1e-9)
        assert r.true_depth_p99_px == pytest.approx(0.7, abs=1e-9)
        assert r.achieved_p99_px == pytest.approx(0.7, abs=1e-9)
        assert r.achieved_ratio_p50 == pytest.approx(1.0) or r.v_lo == 0.0


def test_tracker_error_splits_bias_from_jitter(build: Any) -> None:
    inp = build(noise_px=0.0, start_scale=0.0, track_offset={k: 0.3 for k in range(40)})
    trk = tracker_error(inp)
    assert trk is not None and trk.frames == 40
    assert trk.bias_px == pytest.approx(0.3, abs=1e-9) and trk.jitter_px < 1e-9


def test_no_frame_at_rest_is_said_not_raised(build: Any) -> None:
    # far from the goal the controller never rests: no bias to split, the rest still reported
    inp = build(noise_px=0.0, steps=10, start_scale=1.0, d_fn=lambda k, s: 1)
    assert np.all(np.linalg.norm(inp.commands, axis=1) >= 1e-3)
    assert tracker_error(inp) is None
    md = markdown("t", residual_sources(inp), [], None)
    assert "no tracked frame with ||V|| < 0.001" in md and "| ‖V‖ bin |" in md


def test_progress_is_the_plans_decrease_per_step(build: Any) -> None:
    inp = build(noise_px=0.0, steps=20, start_scale=1.0, d_fn=lambda k, s: 1)
    model = XiModel(eps_trk=0.01, xi0=0.0, k1=0.0, k2=0.0, width=640)  # xi_bar = 0
    rows = progress_rows(inp, model)
    assert sum(r.triggers for r in rows) == 20
    s_star = np.asarray(inp.scenario.target.desired_features)
    first = inp.records[0].plan
    e = np.linalg.norm(np.asarray(first.states) - s_star, axis=1)
    top = rows[0]
    assert top.e_lo == 30.0 and e[0] > 30.0
    want = [(float(np.linalg.norm(r.plan.states[0] - s_star))
             - float(np.linalg.norm(r.plan.states[-2] - s_star))) / (len(r.plan.states) - 2)
            for r in inp.records if np.linalg.norm(r.plan.states[0] - s_star) > 30.0]
    assert top.progress_px == pytest.approx(float(np.median(want)))
    assert top.share_progress_above_xi == pytest.approx(np.mean(np.asarray(want) > 0.0))  # xi = 0
    assert "progress > xi_bar" in markdown("t", residual_sources(inp), rows, tracker_error(
        build(noise_px=0.0, start_scale=0.0)))


def test_no_truth_is_an_error(build: Any) -> None:
    inp = build(steps=5)
    bare = make_input(inp.scenario, [r.__class__(**{**r.__dict__, "truth": None})
                                     for r in inp.records], inp.audit_features, z_star=inp.z_star)
    with pytest.raises(VerifyError, match="no ground truth"):
        residual_sources(bare)


def test_goal_modes_against_the_decoupled_scalar_riccati() -> None:
    """With r_trans = r_rot the LQ problem decouples along the singular directions of
    B = dt L(s*, z*): each mode is x+ = x + sigma u with cost q x^2 + r u^2, whose DARE is
    p = (q sigma^2 + sqrt(q^2 sigma^4 + 4 q r sigma^2)) / (2 sigma^2) and whose closed loop
    is 1 - sigma^2 p / (r + sigma^2 p)."""
    from pathlib import Path

    from replay.config.scenario import load_scenario
    from replay.stack.scene import build_scene
    from verify.analysis.limits import goal_modes

    root = Path(__file__).resolve().parents[3]
    sc = load_scenario(root / "datasets" / "scenarios" / "paper.toml")
    r = sc.mpc.r_rot
    sc = sc.replace(mpc={"r_trans": r})
    modes = goal_modes(sc, build_scene(sc).z_star)
    q = sc.mpc.q
    want = []
    for sg in modes.gains_px:
        p = (q * sg**2 + np.sqrt(q**2 * sg**4 + 4 * q * r * sg**2)) / (2 * sg**2)
        want.append(1.0 - sg**2 * p / (r + sg**2 * p))
    assert np.allclose(modes.closed_loop, sorted(want), rtol=1e-9, atol=1e-12)
    assert modes.half_life_steps == pytest.approx(np.log(0.5) / np.log(max(want)))
    # the paper's weights: two modes move by less than 2 % a step (gains near 1.2 px)
    paper = load_scenario(root / "datasets" / "scenarios" / "paper.toml")
    pm = goal_modes(paper, build_scene(paper).z_star)
    assert min(pm.gains_px) < 2.0 < 20.0 < max(pm.gains_px)
    assert pm.closed_loop[-1] > 0.98
