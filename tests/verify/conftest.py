"""Constructed histories for the audits: the nominal model (5) exact, plus what a test
plants (a disturbance at a step, a tracker offset, a cost change)."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest

from replay.config.scenario import Scenario, load_scenario
from replay.config.validate import dump_toml
from replay.config.ximodel import XiModel
from replay.log import LogWriter
from replay.plants import synthetic as synth
from replay.stack.model import interaction_matrix, nominal_step, predict
from replay.stack.scene import build_scene
from replay.types import F64, Applied, Decision, Plan, StepRecord, TrackResult, Truth
from verify.history import AuditInput, make_input

ROOT = Path(__file__).resolve().parents[2]
PAPER = ROOT / "datasets" / "scenarios" / "paper.toml"


@pytest.fixture(scope="session")
def scenario() -> Scenario:
    """The paper scenario for the synthetic runs below, whose plant is model (5) itself
    (the plan's inputs applied exactly, the depths held): ``trigger.actuation =
    "commanded"`` is that plant's exact actuation model."""
    return load_scenario(PAPER).replace(trigger={"actuation": "commanded"})


@pytest.fixture(scope="session")
def z_star(scenario: Scenario) -> F64:
    return np.asarray(build_scene(scenario).z_star, dtype=float)


@dataclass
class Spec:
    """What to build: run length, the trigger rule ``d_fn(k, s_k)``, noise [px] per
    coordinate, disturbances ``xi_k`` [px] by step, tracker offsets [px] by step."""

    steps: int = 40
    d_fn: Callable[[int, F64], int] = lambda k, s: 3
    noise_px: float = 0.01
    disturb: Mapping[int, float] = field(default_factory=dict)
    track_offset: Mapping[int, float] = field(default_factory=dict)
    certified: bool = True
    power_w: float | None = 10.0
    track_ms: float = 2.0
    solve_ms: float = 5.0
    start_scale: float = 0.5  # s(0) = s* + start_scale (s0_paper - s*)
    seed: int = 0
    policy: str = ""  # a replay.stack.trigger policy deciding d (overrides d_fn), or ""


def controller(sc: Scenario, z: F64, s: F64, gain: float = 2.0) -> F64:
    """A clipped IBVS law ``V = -gain L^+ (s - s*)``, within the bounds (6)."""
    e = s - np.asarray(sc.target.desired_features)
    lmat = interaction_matrix(s, z, sc.camera.focal_px)
    v = -gain * np.linalg.pinv(lmat) @ e
    vmax = np.asarray(sc.mpc.v_max)
    return np.asarray(np.clip(v, -vmax, vmax), dtype=float)


def make_plan(sc: Scenario, z: F64, s: F64, solve_ms: float) -> Plan:
    """A synthetic plan: the controller's V held over the horizon, states by (5)."""
    n_h, m = sc.mpc.horizon, sc.mpc
    inputs = np.tile(controller(sc, z, s), (n_h, 1))
    states = predict(s, inputs, z, sc.camera.focal_px, m.dt)
    e = states - np.asarray(sc.target.desired_features)
    r = np.array([m.r_trans] * 3 + [m.r_rot] * 3)
    cost = float(m.q * np.sum(e[:-1] ** 2) + np.sum(r * inputs**2) + m.p * e[-1] @ e[-1])
    term = float(m.p * e[-1] @ e[-1])
    return Plan(inputs=inputs, states=states, cost=cost, cost_nominal=cost, success=True,
                status="ok", iterations=3, solve_ms=solve_ms, cpu_ms=solve_ms,
                terminal_active=False, terminal_met=term <= sc.trigger.alpha_ef,
                terminal_value=term)


def _disturbance(spec: Spec, k: int, rng: np.random.Generator, n2: int) -> F64:
    xi = rng.normal(0.0, spec.noise_px, n2)
    if k in spec.disturb:  # a planted spike of the given norm, along the first axis
        xi = xi + np.eye(n2)[0] * spec.disturb[k]
    return xi


def _decide(sc: Scenario, z: F64, spec: Spec, plan: Plan, k: int, s: F64) -> Decision:
    if spec.policy:
        from replay.stack.trigger import TriggerPolicy

        return TriggerPolicy(spec.policy, sc, z).decide(plan)
    return Decision(d=spec.d_fn(k, s), policy="test", certified=spec.certified)


def build_records(sc: Scenario, z: F64, spec: Spec) -> tuple[list[StepRecord], F64]:
    """Simulate ``s_{k+1} = f(s_k, V_k) + xi_k`` with the plan's inputs open loop."""
    rng = np.random.default_rng(spec.seed)
    s_star = np.asarray(sc.target.desired_features)
    s = s_star + spec.start_scale * (np.asarray(sc.target.initial_features) - s_star)
    recs: list[StepRecord] = []
    audit = np.empty((spec.steps, s.size))
    plan: Plan | None = None
    k_i, d = 0, 0
    for k in range(spec.steps):
        audit[k] = s + np.eye(s.size)[1] * spec.track_offset.get(k, 0.0)
        trig = k == 0 or k - k_i >= d
        extra: dict[str, object] = {}
        if trig:
            k_i, plan = k, make_plan(sc, z, s, spec.solve_ms)
            dec = _decide(sc, z, spec, plan, k, s)
            d = dec.d
            extra = {"track": TrackResult(features=s.copy(), valid=(True,) * 4, status="ok",
                                          ms=spec.track_ms),
                     "measured": s.copy(), "depths": z.copy(), "plan": plan,
                     "decision": dec}
        assert plan is not None
        v = plan.inputs[k - k_i]
        recs.append(StepRecord(
            k=k, t_ns=int(k * sc.mpc.dt * 1e9), triggered=trig, command=v.copy(),
            applied=Applied(achieved=v.copy(), power_w=spec.power_w),
            truth=Truth(features=s.copy(), depths=z.copy(), t_wc=np.eye(4), t_wt=np.eye(4)),
            **extra))  # type: ignore[arg-type]
        s = nominal_step(s, v, z, sc.camera.focal_px, sc.mpc.dt)
        s = s + _disturbance(spec, k, rng, s.size)
    return recs, audit


def build_input(sc: Scenario, z: F64, spec: Spec | None = None) -> AuditInput:
    recs, audit = build_records(sc, z, spec or Spec())
    return make_input(sc, recs, audit, meta={"origin": "test"}, z_star=z)


Builder = Callable[..., AuditInput]


@pytest.fixture()
def build(scenario: Scenario, z_star: F64) -> Builder:
    """``build(**spec_fields) -> AuditInput`` on the paper scenario (or ``sc=...``)."""

    def make(sc: Scenario | None = None, **kw: object) -> AuditInput:
        return build_input(sc or scenario, z_star, Spec(**kw))  # type: ignore[arg-type]

    return make


# --- synthetic logs (MCAP files with drawn frames) for the report tests ----------------


#: the xi model of the synthetic logs (at 640 px, scaled to theirs): eps_trk and
#: xi_bar(V) = xi0 + k1 |V| + k2 |V|^2 [px]
SYNTHETIC_MODEL = XiModel(eps_trk=0.41, xi0=0.0086, k1=2.75, k2=207.7, width=640)


class SyntheticLogs:
    """Short logs of the paper scenario at 160 px width: the nominal model (5) under the
    clipped IBVS law of :func:`controller` held over the horizon, plus 0.05 px noise and
    the planted disturbances ``disturb`` (step -> norm [px]); frames drawn by
    ``replay.plants.synthetic`` and written with the project's :class:`LogWriter`."""

    def scenario(self, steps: int) -> Scenario:
        from replay.config.scenario import scaled

        sc = scaled(load_scenario(PAPER), 160)  # the plans below are by (5) with z*
        sc = sc.replace(run={"steps": steps}, trigger={"policy": "periodic",
                                                       "actuation": "commanded"},
                        mpc={"depth": "unknown"})
        # a model that covers this plant's residual (the noise below, 0.05 px a coordinate)
        # at the speeds of the IBVS law of these runs, and certifies no trigger before the
        # dots have moved apart (at 160 px the audit's blob tracking of the first frames
        # confuses neighbouring dots)
        return sc.model_copy(update={"xi_model": SYNTHETIC_MODEL})

    def write(self, sc: Scenario, out: Path, disturb: Mapping[int, float] | None = None
              ) -> None:
        from replay.stack.trigger import TriggerPolicy

        z = np.asarray(build_scene(sc).z_star, dtype=float)
        rng = np.random.default_rng(0)
        policy = TriggerPolicy(sc.trigger.policy, sc, z)
        cam = sc.camera
        meta = {"scenario_toml": dump_toml(sc.to_dict()), "scenario": sc.name,
                "policy": sc.trigger.policy, "plant": "synthetic"}
        s = np.asarray(sc.target.initial_features, dtype=float)
        with LogWriter(out, meta=meta, width=cam.width, height=cam.height,
                       focal_px=cam.focal_px) as w:
            k_i, d, plan = 0, 0, None
            for k in range(sc.run.steps):
                extra: dict[str, object] = {}
                if plan is None or k - k_i >= d:
                    k_i, plan = k, make_plan(sc, z, s, 5.0)
                    dec = policy.decide(plan)
                    d = dec.d
                    extra = {"track": TrackResult(features=s.copy(), valid=(True,) * 4,
                                                  status="ok", ms=2.0),
                             "measured": s.copy(), "depths": z.copy(), "plan": plan,
                             "decision": dec}
                v = plan.inputs[k - k_i]
                rec = StepRecord(k=k, t_ns=int(k * sc.mpc.dt * 1e9), triggered=k == k_i,
                                 command=v.copy(), applied=Applied(achieved=v.copy(),
                                                                   power_w=5.0),
                                 truth=Truth(features=s.copy(), depths=z.copy(),
                                             t_wc=np.eye(4), t_wt=np.eye(4)),
                                 **extra)  # type: ignore[arg-type]
                w.add_step(rec, synth.render(s, radius=4.0, width=cam.width,
                                             height=cam.height))
                s = predict(s, v[None, :], z, cam.focal_px, sc.mpc.dt)[1]
                s = s + rng.normal(0, 0.05, s.size)
                if disturb and k in disturb:
                    s = s + np.eye(s.size)[0] * disturb[k]


@pytest.fixture(scope="session")
def synthetic() -> SyntheticLogs:
    return SyntheticLogs()
