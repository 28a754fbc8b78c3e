"""Scenario files (``datasets/scenarios/*.toml``), format 1, validated on load.

A scenario holds everything a run needs: the camera, the target (desired and initial
features, desired pose), the OCP (9a)-(9d), the trigger (19), the run length, the seed,
the tracker, the noise and the disturbances. Every key is required; an unknown key, a
missing key, a wrong type or an out-of-range value is a :class:`ConfigError` that names
the file, the key and what is allowed.

Every value the paper does not publish (lambda, Q, R, P, xi_bar, sigma, B, eps0,
alpha_Ef, the noise) is ours; ``replay.stack.weights`` states the rule behind each.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import tomllib
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from replay.errors import ConfigError

FORMAT = 1
POLICIES = ("periodic", "self", "self-first", "certified")


def _f(lo: float, hi: float, lo_open: bool = False, hi_open: bool = False) -> Callable[..., Any]:
    def check(where: str, key: str, x: Any) -> float:
        if isinstance(x, bool) or not isinstance(x, int | float):
            raise ConfigError(f"{where}: key '{key}' must be a number, got {type(x).__name__}")
        xf = float(x)
        bad = (
            not math.isfinite(xf)
            or xf < lo
            or xf > hi
            or (lo_open and xf == lo)
            or (hi_open and xf == hi)
        )
        if bad:
            rng = f"{'(' if lo_open else '['}{lo:g}, {hi:g}{')' if hi_open else ']'}"
            raise ConfigError(f"{where}: key '{key}' = {x!r} is out of range {rng}")
        return xf

    return check


def _i(lo: int, hi: int) -> Callable[..., Any]:
    def check(where: str, key: str, x: Any) -> int:
        if isinstance(x, bool) or not isinstance(x, int):
            raise ConfigError(f"{where}: key '{key}' must be an integer, got {type(x).__name__}")
        if not lo <= x <= hi:
            raise ConfigError(f"{where}: key '{key}' = {x} is out of range [{lo}, {hi}]")
        return x

    return check


def _s(*choices: str) -> Callable[..., Any]:
    def check(where: str, key: str, x: Any) -> str:
        if not isinstance(x, str):
            raise ConfigError(f"{where}: key '{key}' must be a string, got {type(x).__name__}")
        if choices and x not in choices:
            raise ConfigError(f"{where}: key '{key}' = {x!r} is not one of {', '.join(choices)}")
        return x

    return check


def _vec(n: int, lo: float = -1e9, hi: float = 1e9, lo_open: bool = False) -> Callable[..., Any]:
    elem = _f(lo, hi, lo_open=lo_open)

    def check(where: str, key: str, x: Any) -> tuple[float, ...]:
        if not isinstance(x, list) or len(x) != n:
            raise ConfigError(f"{where}: key '{key}' must be a list of {n} numbers")
        return tuple(elem(where, f"{key}[{i}]", xi) for i, xi in enumerate(x))

    return check


# Public names of the field checkers, for the other validated files (replay.config.ximodel).
check_number, check_int, check_str = _f, _i, _s


def _policy(where: str, key: str, x: Any) -> str:
    return validate_policy(x, f"{where}: key '{key}'")


def validate_policy(x: Any, where: str) -> str:
    """A policy name: ``periodic``, ``self``, ``self-first``, ``certified`` or ``fixed:K``
    with K >= 1."""
    if isinstance(x, str):
        if x in POLICIES:
            return x
        if x.startswith("fixed:") and x[6:].isdigit() and int(x[6:]) >= 1:
            return x
    raise ConfigError(f"{where} = {x!r} is not a policy (periodic, self, self-first, certified, "
                     "fixed:K)")


SCHEMA: dict[str, dict[str, Callable[..., Any]]] = {
    "camera": {"width": _i(16, 8192), "height": _i(16, 8192), "focal_px": _f(1.0, 1e5)},
    "target": {
        "desired_features": _vec(8, -1e4, 1e4),
        "initial_features": _vec(8, -1e4, 1e4),
        "desired_pose": _vec(6, -10.0, 10.0),
        "paper_initial_pose": _vec(6, -10.0, 10.0),
    },
    "mpc": {
        "horizon": _i(2, 50),
        "dt": _f(0.0, 10.0, lo_open=True),
        "v_max": _vec(6, 0.0, 10.0, lo_open=True),
        "u_bounds": _vec(2, -1e4, 1e4),
        "v_bounds": _vec(2, -1e4, 1e4),
        "q": _f(0.0, 1e9, lo_open=True),
        "r_trans": _f(0.0, 1e12, lo_open=True),
        "r_rot": _f(0.0, 1e12, lo_open=True),
        "p": _f(0.0, 1e12, lo_open=True),
        "depth": _s("unknown", "known"),
        "backend": _s("fast", "ipopt"),
        "terminal": _s("soft", "hard", "none"),
        "terminal_penalty": _f(0.0, 1e12, lo_open=True),
        "max_iter": _i(1, 1000),
    },
    "trigger": {
        "policy": _policy,
        "xi_bar": _f(0.0, 1e6, lo_open=True),
        "sigma": _f(0.0, 1.0, lo_open=True, hi_open=True),
        "B": _f(0.0, 1.0, lo_open=True),
        "eps0": _f(0.0, 1e6, lo_open=True),
        "alpha_ef": _f(0.0, 1e15, lo_open=True),
        "norm": _s("literal", "squared"),
        "tie_eps": _f(0.0, 1e6),
    },
    "run": {
        "steps": _i(1, 10_000_000),
        "seed": _i(0, 2**63 - 1),
        "tracker": _s("blobs", "orb", "aruco", "apriltag", "ideal"),
    },
    "noise": {
        "feature_sigma_px": _f(0.0, 100.0),
        "image_sigma": _f(0.0, 128.0),
        "blur_px": _f(0.0, 20.0),
    },
    "disturbance": {
        "velocity_scale": _f(0.0, 10.0),
        "velocity_noise": _f(0.0, 10.0),
        "push_step": _i(-1, 10_000_000),
        "push_velocity": _vec(3, -10.0, 10.0),
        "push_steps": _i(0, 10_000_000),
    },
}


# Keys of the certified policy (replay.stack.certify): optional, with these defaults, so older
# scenarios and the scenarios embedded in older logs keep loading; they enter the
# controller hash only for the ``certified`` policy (no other policy reads them).
CERTIFIED_KEYS: dict[str, tuple[Any, Callable[..., Any]]] = {
    "xi_model": ("", _s()),  # the xi-model.toml, relative to the scenario file
    "eps_goal": (0.25, _f(0.0, 1e6)),  # [px] hold only when ||e_hat|| <= eps_goal
    "eps_hold": (1.0, _f(0.0, 1e6, lo_open=True)),  # [px] certified bound while holding
    "d_max": (50, _i(1, 100_000)),  # longest hold [steps]
}


@dataclass(frozen=True)
class Camera:
    width: int
    height: int
    focal_px: float

    @property
    def centre(self) -> tuple[float, float]:
        """The paper's image origin in OpenCV pixel coordinates: ((W-1)/2, (H-1)/2)."""
        return ((self.width - 1) / 2.0, (self.height - 1) / 2.0)


@dataclass(frozen=True)
class Target:
    desired_features: tuple[float, ...]
    initial_features: tuple[float, ...]
    desired_pose: tuple[float, ...]
    paper_initial_pose: tuple[float, ...]


@dataclass(frozen=True)
class MpcConfig:
    horizon: int
    dt: float
    v_max: tuple[float, ...]
    u_bounds: tuple[float, ...]
    v_bounds: tuple[float, ...]
    q: float
    r_trans: float
    r_rot: float
    p: float
    depth: str
    backend: str
    terminal: str
    terminal_penalty: float
    max_iter: int


@dataclass(frozen=True)
class TriggerConfig:
    policy: str
    xi_bar: float
    sigma: float
    B: float
    eps0: float
    alpha_ef: float
    norm: str
    tie_eps: float
    xi_model: str = ""
    eps_goal: float = 0.25
    eps_hold: float = 1.0
    d_max: int = 50


@dataclass(frozen=True)
class RunConfig:
    steps: int
    seed: int
    tracker: str


@dataclass(frozen=True)
class NoiseConfig:
    feature_sigma_px: float
    image_sigma: float
    blur_px: float


@dataclass(frozen=True)
class DisturbanceConfig:
    velocity_scale: float
    velocity_noise: float
    push_step: int
    push_velocity: tuple[float, ...]
    push_steps: int


@dataclass(frozen=True)
class Scenario:
    name: str
    description: str
    camera: Camera
    target: Target
    mpc: MpcConfig
    trigger: TriggerConfig
    run: RunConfig
    noise: NoiseConfig
    disturbance: DisturbanceConfig
    xi_model: Any = None  # replay.config.ximodel.XiModel of trigger.xi_model, once resolved

    def to_dict(self) -> dict[str, Any]:
        """The scenario as plain TOML-able data (format 1)."""
        d: dict[str, Any] = {"format": FORMAT, "name": self.name, "description": self.description}
        for sec in SCHEMA:
            d[sec] = {k: _plain(v) for k, v in dataclasses.asdict(getattr(self, sec)).items()}
        if self.xi_model is not None:
            d["xi_model"] = self.xi_model.to_dict()
        return d

    def controller_hash(self) -> str:
        """SHA-256 over what decides the controller's output: camera, target, OCP,
        trigger and tracker (not the run length, seed or plant disturbances)."""
        d = self.to_dict()
        key = {k: d[k] for k in ("camera", "target", "mpc", "trigger")}
        key["tracker"] = self.run.tracker
        if self.trigger.policy == "certified":  # the model's numbers, not its file name
            key["xi_model"] = d.get("xi_model")
            key["trigger"] = {k: v for k, v in d["trigger"].items() if k != "xi_model"}
        else:
            key["trigger"] = {k: v for k, v in d["trigger"].items() if k not in CERTIFIED_KEYS}
        blob = json.dumps(key, sort_keys=True, separators=(",", ":")).encode()
        return hashlib.sha256(blob).hexdigest()[:16]

    def replace(self, **sections: Mapping[str, Any]) -> Scenario:
        """A copy with some keys of some sections replaced (and validated)."""
        d = self.to_dict()
        for sec, kv in sections.items():
            if sec == "xi_model":
                d[sec] = dict(kv)
                continue
            if sec not in SCHEMA:
                raise ConfigError(f"override: unknown section '{sec}'")
            d[sec].update(kv)
        return scenario_from_dict(d, "override")


def _plain(v: Any) -> Any:
    return list(v) if isinstance(v, tuple) else v


_CLASSES: dict[str, Any] = {
    "camera": Camera,
    "target": Target,
    "mpc": MpcConfig,
    "trigger": TriggerConfig,
    "run": RunConfig,
    "noise": NoiseConfig,
    "disturbance": DisturbanceConfig,
}


def scenario_from_dict(d: Mapping[str, Any], where: str) -> Scenario:
    """Validate plain data (as parsed from TOML) into a :class:`Scenario`."""
    if not isinstance(d, Mapping):
        raise ConfigError(f"{where}: a scenario must be a table")
    if "format" not in d:
        raise ConfigError(f"{where}: missing key 'format' (expected {FORMAT})")
    if d["format"] != FORMAT:
        raise ConfigError(f"{where}: key 'format' = {d['format']!r}, only format {FORMAT} is known")
    top = {"format", "name", "description", "xi_model", *SCHEMA}
    for k in d:
        if k not in top:
            raise ConfigError(f"{where}: unknown key '{k}' (allowed: {', '.join(sorted(top))})")
    for k in ("name", "description"):
        if k not in d:
            raise ConfigError(f"{where}: missing key '{k}'")
    name = _s()(where, "name", d["name"])
    desc = _s()(where, "description", d["description"])
    parts: dict[str, Any] = {}
    for sec, fields in SCHEMA.items():
        raw = d.get(sec)
        if not isinstance(raw, Mapping):
            raise ConfigError(f"{where}: missing table [{sec}]")
        optional = CERTIFIED_KEYS if sec == "trigger" else {}
        for k in raw:
            if k not in fields and k not in optional:
                allowed = ", ".join(sorted([*fields, *optional]))
                raise ConfigError(f"{where}: unknown key '{sec}.{k}' (allowed: {allowed})")
        vals = {}
        for k, check in fields.items():
            if k not in raw:
                raise ConfigError(f"{where}: missing key '{sec}.{k}'")
            vals[k] = check(where, f"{sec}.{k}", raw[k])
        for k, (_, check) in optional.items():
            if k in raw:
                vals[k] = check(where, f"{sec}.{k}", raw[k])
        parts[sec] = _CLASSES[sec](**vals)
    sc = Scenario(name=name, description=desc, xi_model=_xi_table(d, where), **parts)
    _cross_checks(sc, where)
    return sc


def _xi_table(d: Mapping[str, Any], where: str) -> Any:
    """The scenario's resolved ``[xi_model]`` table (a log's embedded scenario carries it)."""
    if "xi_model" not in d:
        return None
    from replay.config.ximodel import xi_model_from_dict

    return xi_model_from_dict(dict(d["xi_model"]), f"{where} [xi_model]")


def _cross_checks(sc: Scenario, where: str) -> None:
    if sc.trigger.eps_goal >= sc.trigger.eps_hold:
        raise ConfigError(f"{where}: key 'trigger.eps_goal' = {sc.trigger.eps_goal:g} must be "
                          f"below 'trigger.eps_hold' = {sc.trigger.eps_hold:g}")
    m = sc.mpc
    if not m.u_bounds[0] < m.u_bounds[1] or not m.v_bounds[0] < m.v_bounds[1]:
        raise ConfigError(
            f"{where}: keys 'mpc.u_bounds'/'mpc.v_bounds' must be [min, max], min < max"
        )
    a_eps = m.p * sc.trigger.eps0**2  # alpha_eps of Assumption 4 (constants.alpha_eps)
    if not 0.0 < sc.trigger.alpha_ef < a_eps:
        raise ConfigError(
            f"{where}: key 'trigger.alpha_ef' = {sc.trigger.alpha_ef:g} is out of range "
            f"(0, alpha_eps = {a_eps:g})"
        )


def rescale(sc: Scenario, f: float, width: int, height: int,
            u_bounds: tuple[float, float], v_bounds: tuple[float, float]) -> Scenario:
    """The scenario for a camera of ``width`` x ``height`` [px] whose focal length is ``f``
    times the scenario's: features, focal length, ``xi_bar``, ``eps0``, ``eps_goal``,
    ``eps_hold`` and the feature
    noise scale with ``f``, ``q`` and ``p`` (weights per px^2) with ``1 / f^2``; the image
    bounds (7) are the given ones [px]. Then the cost (9a), the terminal set (9d) and every
    term of (19) that decides d are unchanged."""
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


def read_toml(path: str | Path) -> dict[str, Any]:
    """Read a TOML file (scenario, topic map, budget, platform); a missing, unreadable or
    invalid file is a one-line :class:`ConfigError` naming it."""
    p = Path(path)
    try:
        text = p.read_bytes().decode("utf-8")
    except FileNotFoundError as err:
        raise ConfigError(f"{p}: no such file") from err
    except (OSError, UnicodeDecodeError) as err:
        raise ConfigError(f"{p}: cannot read: {err}") from err
    return parse_toml(text, str(p))


def parse_toml(text: str, where: str) -> dict[str, Any]:
    """TOML text to data; a syntax error is a :class:`ConfigError` naming ``where``."""
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"{where}: not valid TOML: {err}") from err


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario file; every fault is a one-line :class:`ConfigError`.
    A ``trigger.xi_model`` is read from its path relative to the scenario file."""
    sc = scenario_from_dict(read_toml(path), str(path))
    if sc.trigger.xi_model and sc.xi_model is None:
        from replay.config.ximodel import load_xi_model

        model_path = Path(path).parent / sc.trigger.xi_model
        sc = dataclasses.replace(sc, xi_model=load_xi_model(model_path))
    return sc


def with_xi_model(sc: Scenario, path: str | Path) -> Scenario:
    """``sc`` with the xi model of ``path`` (``--xi-model FILE``); ``trigger.xi_model``
    then names that file."""
    from replay.config.ximodel import load_xi_model

    model = load_xi_model(path)
    trig = dataclasses.replace(sc.trigger, xi_model=str(path))
    return dataclasses.replace(sc, trigger=trig, xi_model=model)


def scenario_from_text(text: str, where: str) -> Scenario:
    """Parse TOML text and validate it."""
    return scenario_from_dict(parse_toml(text, where), where)


def dump_toml(d: Mapping[str, Any]) -> str:
    """A minimal TOML writer for scenario-shaped data (tables of scalars and lists)."""
    lines: list[str] = []
    for k, v in d.items():
        if not isinstance(v, Mapping):
            lines.append(f"{k} = {_toml_value(v)}")
    for k, v in d.items():
        if isinstance(v, Mapping):
            lines.append(f"\n[{k}]")
            lines.extend(f"{kk} = {_toml_value(vv)}" for kk, vv in v.items())
    return "\n".join(lines) + "\n"


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int | float):
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {type(v).__name__} as TOML")

