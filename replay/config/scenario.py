"""Scenario files (``datasets/scenarios/*.toml``), format 1, validated on load.

A scenario holds everything a run needs: the camera, the target (desired and initial
features, desired pose), the OCP (9a)-(9d), the trigger (19), the run length, the seed,
the tracker, the noise and the disturbances: one pydantic model per TOML table
(:mod:`replay.config.validate` says how to add a key). Every key is required; an unknown
key, a missing key, a wrong type or an out-of-range value is a :class:`ConfigError` that
names the file, the key, the value and what is allowed.

Every value the paper does not publish (lambda, Q, R, P, xi_bar, sigma, B, eps0,
alpha_Ef, the noise) is ours; ``replay.stack.weights`` states the rule behind each.
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Annotated, Literal

from pydantic import Field, field_validator, model_validator

from replay.config.validate import (
    FORMAT,
    Table,
    TomlTable,
    TomlValue,
    file_error,
    key_error,
    model_from_dict,
    parse_toml,
    read_toml,
)
from replay.config.ximodel import XiModel, load_xi_model
from replay.errors import ConfigError
from replay.policy import not_a_policy, parse_policy
from replay.resources import resolve
from replay.tracker import TRACKERS


def is_policy(x: object) -> bool:
    """A name of the policy registry (:data:`replay.policy.POLICIES`): ``self``, ``fixed:3``."""
    try:
        parse_policy(x, "policy")
    except ConfigError:
        return False
    return True


def validate_policy(x: object, where: str) -> str:
    """A policy name (:func:`is_policy`), else a :class:`ConfigError` naming ``where``."""
    return str(parse_policy(x, where))


# One class per TOML table; every key is required (replay.config.validate says how to add
# one). Pixel keys are in the paper's centred image coordinates [px].

FeaturePx = Annotated[float, Field(ge=-1e4, le=1e4)]  # one feature coordinate [px]
PoseValue = Annotated[float, Field(ge=-10.0, le=10.0)]  # [m] or [rad]; a push [m/s]
SpeedLimit = Annotated[float, Field(gt=0.0, le=10.0)]  # [m/s] or [rad/s]
BoundPx = Annotated[float, Field(ge=-1e4, le=1e4)]  # an image bound [px]


class Camera(Table):
    width: int = Field(ge=16, le=8192)  # [px]
    height: int = Field(ge=16, le=8192)  # [px]
    focal_px: float = Field(ge=1.0, le=1e5)  # [px]

    @property
    def centre(self) -> tuple[float, float]:
        """The paper's image origin in OpenCV pixel coordinates: ((W-1)/2, (H-1)/2)."""
        return ((self.width - 1) / 2.0, (self.height - 1) / 2.0)


class Target(Table):
    desired_features: tuple[FeaturePx, ...] = Field(min_length=8, max_length=8)  # s*
    initial_features: tuple[FeaturePx, ...] = Field(min_length=8, max_length=8)  # s(0)
    desired_pose: tuple[PoseValue, ...] = Field(min_length=6, max_length=6)  # p*
    paper_initial_pose: tuple[PoseValue, ...] = Field(min_length=6, max_length=6)  # p(0)


class MpcConfig(Table):
    """The OCP (9a)-(9d)."""

    horizon: int = Field(ge=2, le=50)  # N
    dt: float = Field(gt=0.0, le=10.0)  # [s]
    v_max: tuple[SpeedLimit, ...] = Field(min_length=6, max_length=6)
    u_bounds: tuple[BoundPx, ...] = Field(min_length=2, max_length=2)  # [min, max]
    v_bounds: tuple[BoundPx, ...] = Field(min_length=2, max_length=2)  # [min, max]
    q: float = Field(gt=0.0, le=1e9)  # [1/px^2]
    r_trans: float = Field(gt=0.0, le=1e12)
    r_rot: float = Field(gt=0.0, le=1e12)
    p: float = Field(gt=0.0, le=1e12)  # [1/px^2]
    depth: Literal["unknown", "known", "estimated"]
    backend: Literal["fast", "rti", "ipopt"]
    terminal: Literal["soft", "hard", "none"]
    terminal_penalty: float = Field(gt=0.0, le=1e12)
    max_iter: int = Field(ge=1, le=1000)
    # The input set of the OCP: "box" is (6) with v_max (the paper's); "realisable" the set
    # the robot realises, given by one or both of: the box v_real (fitted by stibvs-verify
    # calibrate from commanded vs achieved twists; v_max without it), and the platform's
    # joint-rate limits through the arm's damped inverse Jacobian at the trigger,
    # |R V| <= (1 - rate_margin) joint_rate_limits per joint, as rows of the OCP (R from
    # Plant.joint_rate_map, held over the horizon, logged on /stibvs/actuation/rates).
    # Optional, so older scenarios and logs load with the paper's box.
    input_set: Literal["box", "realisable"] = "box"
    v_real: tuple[SpeedLimit, ...] = ()  # [m/s] x3, [rad/s] x3
    joint_rate_limits: tuple[SpeedLimit, ...] = ()  # [m/s or rad/s] per joint
    rate_margin: float = Field(default=0.1, ge=0.0, lt=1.0)
    # The twist the OCP's model (5) moves the camera with: "commanded" (the paper's: the
    # robot realises V), or "plant": M V, with M the plant's map from the commanded to the
    # realised twist linearised at the trigger (the arm's Jacobian through its damped
    # inverse, logged on /stibvs/actuation/map), held over the horizon. Optional, so older
    # scenarios and logs load with the paper's model.
    actuation: Literal["commanded", "plant"] = "commanded"

    @model_validator(mode="after")
    def _bounds_ordered(self) -> MpcConfig:
        if not self.u_bounds[0] < self.u_bounds[1] or not self.v_bounds[0] < self.v_bounds[1]:
            raise file_error("keys 'mpc.u_bounds'/'mpc.v_bounds' must be [min, max], min < max")
        if self.input_set == "realisable" and not self.v_real and not self.joint_rate_limits:
            raise file_error("key 'mpc.input_set' = 'realisable' needs 'mpc.v_real' (6 bounds, "
                             "stibvs-verify calibrate fits them) or 'mpc.joint_rate_limits' "
                             "(one per joint of the platform), or both")
        if self.v_real and len(self.v_real) != 6:
            raise file_error(f"key 'mpc.v_real' must hold 6 bounds, got {len(self.v_real)}")
        return self

    @property
    def input_bounds(self) -> tuple[float, ...]:
        """The bounds of (6) the OCP uses: ``v_real`` for the realisable set that has one,
        else ``v_max`` [m/s] x3, [rad/s] x3."""
        return self.v_real if self.input_set == "realisable" and self.v_real else self.v_max

    @property
    def joint_rate_rows(self) -> bool:
        """Whether the platform's joint-rate limits are rows of the OCP (the realisable set
        through the arm's Jacobian)."""
        return self.input_set == "realisable" and bool(self.joint_rate_limits)

    @property
    def model_depth(self) -> bool:
        """Whether the model's depths come with each solve (known or estimated), not z*."""
        return self.depth != "unknown"


class TriggerConfig(Table):
    """The self-triggering condition (19)."""

    policy: str
    xi_bar: float = Field(gt=0.0, le=1e6)  # [px]
    sigma: float = Field(gt=0.0, lt=1.0)
    B: float = Field(gt=0.0, le=1.0)
    eps0: float = Field(gt=0.0, le=1e6)  # [px]
    alpha_ef: float = Field(gt=0.0, le=1e15)
    norm: Literal["literal", "squared"]
    tie_eps: float = Field(ge=0.0, le=1e6)
    # Keys of the certified policy (replay.stack.certify): optional, with these defaults, so
    # older scenarios and the scenarios embedded in older logs keep loading; they enter the
    # controller hash only for the ``certified`` policy (no other policy reads them).
    xi_model: str = ""  # the xi-model.toml, relative to the scenario file
    eps_goal: float = Field(default=0.25, ge=0.0, le=1e6)  # [px] hold only within it
    eps_hold: float = Field(default=1.0, gt=0.0, le=1e6)  # [px] certified bound holding
    d_max: int = Field(default=50, ge=1, le=100_000)  # longest hold [steps]
    # the approach certificate (replay.stack.certify): the tight decrease (19)/(20), or the
    # error envelope (ultimate boundedness)
    approach: Literal["decrease", "envelope"] = "decrease"
    # what an approach certificate predicts the robot does with the plan's inputs: the
    # commanded twists (model (5) as the MPC plans), or the twists the plant's kinematic
    # model says it realises for them, applied open loop from the trigger
    # (``Plant.realised_twists``: joint-rate and position limits, singularities)
    actuation: Literal["commanded", "plant"] = "commanded"
    # where the robot rests away from s* (the plan moves the features by less than the
    # tracker's bound: an unreachable goal, a local minimum) and no approach certificate
    # holds: "none" calls at every step there; "hold" holds with V = 0, certified to stay
    # within eps_hold of where the error was (replay.stack.certify.certify_rest)
    rest: Literal["none", "hold"] = "none"

    @field_validator("policy")
    @classmethod
    def _policy(cls, v: str) -> str:
        if not is_policy(v):
            raise key_error(not_a_policy())
        return v


class RunConfig(Table):
    steps: int = Field(ge=1, le=10_000_000)
    seed: int = Field(ge=0, le=2**63 - 1)
    tracker: str
    blob_polarity: Literal["dark", "light"] = "dark"  # the blob tracker's dots on the board
    #: the blob tracker's ellipse-residual limit: "absolute" (0.9 px), or "relative" (that,
    #: or 0.1 times the dot's equivalent radius where larger: large dots under pixel noise)
    blob_residual: Literal["absolute", "relative"] = "absolute"

    @field_validator("tracker")
    @classmethod
    def _tracker(cls, v: str) -> str:
        if v not in TRACKERS.names():
            raise key_error(f"is not a tracker ({', '.join(TRACKERS.names())})")
        return v


MarkerId = Annotated[int, Field(ge=0, le=1_000_000)]


class MarkerTable(Table):
    """``[marker]`` (optional, in a scenario and in a topic map) for ``aruco``/``apriltag``:
    the dictionary (``""``: the tracker's default), the ids (one: its 4 corners; four: their
    centres; none: the lowest id found) and the marker's side [m] (0: unknown; else z* by
    PnP)."""

    dictionary: str = ""
    ids: tuple[MarkerId, ...] = ()
    size_m: float = Field(default=0.0, ge=0.0, le=100.0)  # [m]

    @field_validator("ids")
    @classmethod
    def _count(cls, v: tuple[int, ...]) -> tuple[int, ...]:
        if len(v) not in (0, 1, 4):
            raise key_error("must be a list of 0, 1 or 4 ids")
        return v


class NoiseConfig(Table):
    feature_sigma_px: float = Field(ge=0.0, le=100.0)  # [px]
    image_sigma: float = Field(ge=0.0, le=128.0)  # [grey levels]
    blur_px: float = Field(ge=0.0, le=20.0)  # [px]


class DisturbanceConfig(Table):
    velocity_scale: float = Field(ge=0.0, le=10.0)
    velocity_noise: float = Field(ge=0.0, le=10.0)  # [m/s, rad/s]
    push_step: int = Field(ge=-1, le=10_000_000)  # -1: no push
    push_velocity: tuple[PoseValue, ...] = Field(min_length=3, max_length=3)  # [m/s]
    push_steps: int = Field(ge=0, le=10_000_000)


class Scenario(Table):
    """A whole scenario file (format 1): a frozen record, validated on construction."""

    name: str
    description: str
    camera: Camera
    target: Target
    mpc: MpcConfig
    trigger: TriggerConfig
    run: RunConfig
    noise: NoiseConfig
    disturbance: DisturbanceConfig
    xi_model: XiModel | None = None  # the model of trigger.xi_model, once resolved
    marker: MarkerTable = MarkerTable()

    @model_validator(mode="after")
    def _cross_checks(self) -> Scenario:
        tr = self.trigger
        if tr.eps_goal >= tr.eps_hold:
            raise file_error(f"key 'trigger.eps_goal' = {tr.eps_goal:g} must be below "
                             f"'trigger.eps_hold' = {tr.eps_hold:g}")
        a_eps = self.mpc.p * self.trigger.eps0**2  # alpha_eps of Assumption 4
        if not 0.0 < self.trigger.alpha_ef < a_eps:
            raise file_error(
                f"key 'trigger.alpha_ef' = {self.trigger.alpha_ef:g} is out of range "
                f"(0, alpha_eps = {a_eps:g})"
            )
        return self

    def to_dict(self) -> TomlTable:
        """The scenario as plain TOML-able data (format 1)."""
        d: TomlTable = {"format": FORMAT}
        d.update({k: _plain(v) for k, v in self.model_dump(exclude={"xi_model"}).items()})
        if self.xi_model is not None:
            d["xi_model"] = self.xi_model.to_dict()
        return d

    def controller_hash(self) -> str:
        """SHA-256 over what decides the controller's output: camera, target, OCP,
        trigger and tracker (not the run length, seed or plant disturbances). The blob
        polarity and residual limit, the marker table, the input set and the actuation
        model count only when not their defaults, so the hashes of scenarios written
        before them are unchanged."""
        d = self.to_dict()
        key: dict[str, TomlValue | None] = {
            k: d[k] for k in ("camera", "target", "mpc", "trigger")}
        key["tracker"] = self.run.tracker
        mpc = d["mpc"]
        if isinstance(mpc, dict):
            drop = ["actuation"] if self.mpc.actuation == "commanded" else []
            if self.mpc.input_set == "box" and not self.mpc.v_real:
                drop += ["input_set", "v_real"]
            if not self.mpc.joint_rate_rows:
                drop += ["joint_rate_limits", "rate_margin"]
            key["mpc"] = {k: v for k, v in mpc.items() if k not in drop}
        trigger = d["trigger"]
        if not isinstance(trigger, dict):
            raise TypeError("the scenario's [trigger] is not a table")
        if self.trigger.policy in TUBE_POLICIES:  # the model's numbers, not its file name
            key["xi_model"] = d.get("xi_model")
            skip = ["xi_model"]
            skip += ["approach"] if self.trigger.approach == "decrease" else []
            skip += ["actuation"] if self.trigger.actuation == "commanded" else []
            skip += ["rest"] if self.trigger.rest == "none" else []
            key["trigger"] = {k: v for k, v in trigger.items() if k not in skip}
        else:
            key["trigger"] = {k: v for k, v in trigger.items() if k not in CERTIFIED_KEYS}
        if self.run.blob_polarity != "dark":
            key["blob_polarity"] = self.run.blob_polarity
        if self.run.blob_residual != "absolute":
            key["blob_residual"] = self.run.blob_residual
        if self.marker != MarkerTable():
            key["marker"] = d["marker"]
        blob = json.dumps(key, sort_keys=True, separators=(",", ":")).encode()
        return hashlib.sha256(blob).hexdigest()[:16]

    def replace(self, **sections: Mapping[str, TomlValue]) -> Scenario:
        """A copy with some keys of some sections replaced (and validated)."""
        d = self.to_dict()
        for sec, kv in sections.items():
            if sec == "xi_model":
                d[sec] = dict(kv)
                continue
            table = d.get(sec)
            if not isinstance(table, dict):
                raise ConfigError(f"override: unknown section '{sec}'")
            table.update(kv)
        return scenario_from_dict(d, "override")


#: the tables of a scenario, in file order (not the resolved ``[xi_model]``, which a user
#: does not write: a log's embedded scenario carries it)
SECTIONS = tuple(k for k, f in Scenario.model_fields.items()
                 if f.annotation is not str and k != "xi_model")

#: the policies of tube certificates (replay.stack.certify): the keys below are theirs
TUBE_POLICIES = ("certified", "event")

#: the trigger keys only the certified policies read (in the controller hash only for them)
CERTIFIED_KEYS = ("xi_model", "eps_goal", "eps_hold", "d_max", "approach", "actuation",
                  "rest")


def _plain(v: object) -> TomlValue:
    """A model dump's value as TOML data: tables as dicts, tuples as lists."""
    if isinstance(v, dict):
        return {str(k): _plain(x) for k, x in v.items()}
    if isinstance(v, tuple | list):
        return [_plain(x) for x in v]
    if isinstance(v, str | int | float):  # bool is an int
        return v
    raise TypeError(f"cannot write {type(v).__name__} as TOML")


def scenario_from_dict(d: Mapping[str, object], where: str) -> Scenario:
    """Validate plain data (as parsed from TOML) into a :class:`Scenario`; every fault is a
    one-line :class:`ConfigError` naming ``where``, the key, the value and the reason."""
    return model_from_dict(d, Scenario, where)


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario file; every fault is a one-line :class:`ConfigError`.
    A ``trigger.xi_model`` is read from its path relative to the scenario file."""
    sc = scenario_from_dict(read_toml(path), str(path))
    if sc.trigger.xi_model and sc.xi_model is None:
        model = load_xi_model(Path(path).parent / sc.trigger.xi_model)
        sc = sc.model_copy(update={"xi_model": model})
    return sc


def with_xi_model(sc: Scenario, name_or_path: str | Path) -> Scenario:
    """``sc`` with the xi model ``name_or_path`` (``--xi-model``: a built-in name or a
    file); ``trigger.xi_model`` then names it as given."""
    model = load_xi_model(resolve("xi-models", name_or_path))
    trig = sc.trigger.model_copy(update={"xi_model": str(name_or_path)})
    return sc.model_copy(update={"trigger": trig, "xi_model": model})


def scenario_from_text(text: str, where: str) -> Scenario:
    """Parse TOML text and validate it."""
    return scenario_from_dict(parse_toml(text, where), where)


def rescale(sc: Scenario, f: float, width: int, height: int,
            u_bounds: tuple[float, float], v_bounds: tuple[float, float]) -> Scenario:
    """The scenario for a camera of ``width`` x ``height`` [px] whose focal length is ``f``
    times the scenario's: features, focal length, ``xi_bar``, ``eps0``, ``eps_goal``,
    ``eps_hold`` and the feature noise scale with ``f``, ``q`` and ``p`` (weights per
    px^2) with ``1 / f^2``; the image bounds (7) are the given ones [px]. Then the cost
    (9a), the terminal set (9d) and every term of (19) that decides d are unchanged."""
    t, m, tr = sc.target, sc.mpc, sc.trigger
    return sc.replace(
        camera={"width": width, "height": height, "focal_px": sc.camera.focal_px * f},
        target={"desired_features": [x * f for x in t.desired_features],
                "initial_features": [x * f for x in t.initial_features]},
        mpc={"u_bounds": list(u_bounds), "v_bounds": list(v_bounds), "q": m.q / f**2,
             "p": m.p / f**2},
        trigger={"xi_bar": tr.xi_bar * f, "eps0": tr.eps0 * f, "eps_goal": tr.eps_goal * f,
                 "eps_hold": tr.eps_hold * f},
        noise={"feature_sigma_px": sc.noise.feature_sigma_px * f},
    )


def scaled(sc: Scenario, width: int) -> Scenario:
    """The scenario at a smaller resolution (``stibvs-record --width``): :func:`rescale` by
    ``f = width / W``, the height rounded, the bounds the whole image."""
    if not 16 <= width <= sc.camera.width:
        raise ConfigError(f"--width {width}: must be in [16, {sc.camera.width}]")
    f = width / sc.camera.width
    height = round(sc.camera.height * f)
    ub, vb = math.floor((width - 1) / 2), math.floor((height - 1) / 2)
    return rescale(sc, f, width, height, (-ub, ub), (-vb, vb))
