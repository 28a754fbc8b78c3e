"""The rest hold (``trigger.rest = "hold"``): where the plan rests away from s* (its motion
within the tracker's bound) and no approach certificate holds, V = 0 with the hold's tube,
certified to keep the true error within ``eps_hold`` of the one measured; nowhere else."""

from __future__ import annotations

import numpy as np
import pytest

from replay.config.scenario import Scenario
from replay.config.ximodel import XiModel
from replay.stack.certify import certify, certify_rest, plan_at_rest
from replay.stack.scene import build_scene
from replay.stack.trigger import theory, trigger_terms
from replay.types import HOLD_PHASES
from tests.replay.stack.test_certify_envelope import _envelope_scenario, _plan

MODEL = XiModel(eps_trk=0.3, xi0=0.01, k1=0.5, k2=0.0, width=640)


def _resting(sc: Scenario, offset: float, motion: float) -> tuple[np.ndarray, object]:
    """A plan ``offset`` px from s* (each coordinate) that moves its features by
    ``motion`` px in all, evenly over the horizon."""
    s0 = np.asarray(sc.target.desired_features) + offset
    n = sc.mpc.horizon
    step = motion / n / np.sqrt(s0.size)
    states = np.array([s0 - step * j for j in range(n + 1)])
    return s0, _plan(states, np.full((n, 6), 1e-5))


@pytest.fixture()
def sc() -> Scenario:
    return _envelope_scenario().replace(trigger={"rest": "hold", "d_max": 20,
                                                 "actuation": "commanded"})


def _decide(sc: Scenario, plan: object, rest: np.ndarray | None = None) -> object:
    z = np.asarray(build_scene(sc).z_star)
    th = theory(sc, z)
    return certify(plan, sc, z, trigger_terms(plan, sc, z), MODEL,  # type: ignore[arg-type]
                   (th.c_big_f, th.c_e, th.max_p), rest=rest)


def test_a_resting_plan_away_from_the_goal_holds(sc: Scenario) -> None:
    _, plan = _resting(sc, 1.0, 0.05)  # 2.8 px from s*, moving 0.05 px: at rest
    assert plan_at_rest(plan, sc, MODEL)  # type: ignore[arg-type]
    got = _decide(sc, plan)
    cert = got.certificate
    assert got.certified and got.hold and cert.phase == "rest" and cert.phase in HOLD_PHASES
    err = cert.error_px
    assert err == pytest.approx(np.sqrt(8.0))
    assert cert.eps_hold == pytest.approx(err + sc.trigger.eps_hold)  # what it certifies
    # the tube: eps_trk + j xi_bar(0) within eps_hold, d_max at most
    assert got.d == min(sc.trigger.d_max, int((sc.trigger.eps_hold - 0.3) // 0.01))
    assert all(err + b <= cert.eps_hold + 1e-12 for b in cert.beta)


def test_no_rest_hold_where_the_plan_moves_or_the_key_is_off(sc: Scenario) -> None:
    _, moving = _resting(sc, 1.0, 0.5)  # moves more than the tracker's bound (0.3 px)
    assert not plan_at_rest(moving, sc, MODEL)  # type: ignore[arg-type]
    got = _decide(sc, moving)
    assert got.certificate.phase == "approach"
    _, resting = _resting(sc, 1.0, 0.05)
    off = _decide(sc.replace(trigger={"rest": "none"}), resting)
    assert (off.d, off.certified, off.certificate.phase) == (1, False, "approach")
    z = np.asarray(build_scene(sc).z_star)
    assert certify_rest(resting, sc.replace(trigger={"rest": "none"}), MODEL, z, None,
                        None) is None  # type: ignore[arg-type]


def test_near_the_goal_the_ordinary_hold_applies(sc: Scenario) -> None:
    _, plan = _resting(sc, 0.05, 0.01)  # 0.14 px from s*: within eps_goal
    assert not plan_at_rest(plan, sc, MODEL)  # type: ignore[arg-type]
    got = _decide(sc, plan)
    assert got.certificate.phase == "hold" and got.certificate.eps_hold == sc.trigger.eps_hold


def test_a_rest_hold_follows_the_plants_motion_at_rest(sc: Scenario) -> None:
    """With the plant's rest twists the tube follows their rollout: a drift that carries the
    features by more than eps_hold ends the hold before it does."""
    _, plan = _resting(sc, 1.0, 0.05)
    still = _decide(sc, plan, rest=np.zeros((20, 6)))
    drift = np.zeros((20, 6))
    drift[:, 0] = 0.01  # 1 cm/s sideways: about 10 px/s at 0.6 m
    drifting = _decide(sc, plan, rest=drift)
    assert still.certificate.phase == "rest" and still.d == 20
    assert drifting.certificate.phase == "rest" and drifting.d < still.d
