"""The disturbance model of the certified policy: ``xi_bar(V)`` and the tracker's bound
``eps_trk``, as one small record stored in ``xi-model.toml`` (format 1).

The actual system (8) is ``s_{k+1} = f(s_k, V_k) + xi_k``. The paper assumes one constant
``||xi_k|| <= xi_bar``; measured on our runs the true one-step deviation grows steeply
with the input's size (depth-model and actuation error), and the tracked features carry
measurement noise on top. The model separates the two:

- ``eps_trk`` [px]: ``||s_tracked(k) - s_true(k)|| <= eps_trk``, the tracker's error bound.
  It enters the tube once, as its initial radius ``beta_0`` (the prediction starts from a
  measured state), never per step.
- ``eps_trk_goal`` [px]: the same bound on the frames whose tracked error
  ``||s_tracked - s*||`` is within ``goal_radius`` [px] (the tracker's error depends on the
  view; near the goal it is what the hold phase starts from).
- ``xi_bar(V) = xi0 + k1 ||V|| + k2 ||V||^2`` [px], with ``xi0, k1, k2 >= 0`` (so it is
  monotone in ``||V||``): the bound on the norm of the true one-step deviation over all
  2n coordinates under the input ``V``. ``||V||`` is the Euclidean norm of
  ``[Tx Ty Tz wx wy wz]`` taken as plain numbers ([m/s] and [rad/s] mixed).

Pixel quantities are for images ``width`` px wide; :meth:`XiModel.scaled` gives the model
at another width (every coefficient times ``width' / width``, as ``stibvs-record --width``
scales the scenario).
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

from replay.config.scenario import check_int, check_number, check_str, dump_toml, read_toml
from replay.errors import ConfigError

FORMAT = 1
SOURCES = ("truth", "growth")


@dataclass(frozen=True)
class XiModel:
    """``eps_trk`` and ``xi_bar(V)`` (see the module docstring); all [px] at ``width``."""

    eps_trk: float  # tracker error bound [px]
    xi0: float  # xi_bar at V = 0 [px]
    k1: float  # [px per unit ||V||]
    k2: float  # [px per unit ||V||^2]
    width: int  # image width the pixel figures are for [px]
    quantile: float = 0.999  # the quantile of the training residuals the fit covers
    margin: float = 0.0  # relative margin applied on top of the fit
    source: str = "truth"  # "truth" (from ground truth) or "growth" (j-step error growth)
    eps_trk_goal: float = -1.0  # tracker error bound near the goal [px]; < 0: eps_trk
    goal_radius: float = 0.0  # where eps_trk_goal applies: ||s_tracked - s*|| <= it [px]

    def tracker_bound(self, error_px: float) -> float:
        """``beta_0`` [px] for a state whose tracked error is ``error_px``."""
        if self.eps_trk_goal >= 0.0 and error_px <= self.goal_radius:
            return self.eps_trk_goal
        return self.eps_trk

    def xi_bar(self, v_norm: float) -> float:
        """``xi_bar(V) = xi0 + k1 ||V|| + k2 ||V||^2`` [px] for ``v_norm = ||V||``."""
        return self.xi0 + self.k1 * v_norm + self.k2 * v_norm * v_norm

    def scaled(self, width: int) -> XiModel:
        """The model for images ``width`` px wide (every pixel figure times the ratio)."""
        if width == self.width:
            return self
        f = width / self.width
        goal = self.eps_trk_goal * f if self.eps_trk_goal >= 0.0 else self.eps_trk_goal
        return replace(self, eps_trk=self.eps_trk * f, xi0=self.xi0 * f, k1=self.k1 * f,
                       k2=self.k2 * f, width=width, eps_trk_goal=goal,
                       goal_radius=self.goal_radius * f)

    def to_dict(self) -> dict[str, Any]:
        """Plain TOML-able data (format 1)."""
        return {"format": FORMAT, **asdict(self)}

    def digest(self) -> str:
        """A short SHA-256 of the model's numbers (names the model in logs)."""
        blob = json.dumps(self.to_dict(), sort_keys=True, separators=(",", ":")).encode()
        return hashlib.sha256(blob).hexdigest()[:16]


_FIELDS = {
    "eps_trk": check_number(0.0, 1e4),
    "xi0": check_number(0.0, 1e4),
    "k1": check_number(0.0, 1e6),
    "k2": check_number(0.0, 1e6),
    "width": check_int(16, 8192),
    "quantile": check_number(0.0, 1.0, lo_open=True),
    "margin": check_number(0.0, 100.0),
    "source": check_str(*SOURCES),
    "eps_trk_goal": check_number(-1.0, 1e4),
    "goal_radius": check_number(0.0, 1e4),
}


def xi_model_from_dict(d: Any, where: str) -> XiModel:
    """Validate plain data (a parsed ``xi-model.toml``, or a scenario's ``[xi_model]``
    table) into an :class:`XiModel`; every fault is a one-line :class:`ConfigError`
    naming ``where`` and the key. The one validator of the model."""
    if not isinstance(d, dict):
        raise ConfigError(f"{where}: an xi model must be a table")
    fmt = d.get("format", FORMAT)
    if fmt != FORMAT:
        raise ConfigError(f"{where}: key 'format' = {fmt!r}, only format {FORMAT} is known")
    for k in d:
        if k != "format" and k not in _FIELDS:
            raise ConfigError(f"{where}: unknown key '{k}' (allowed: {', '.join(_FIELDS)})")
    required = ("eps_trk", "xi0", "k1", "k2", "width")
    for k in required:
        if k not in d:
            raise ConfigError(f"{where}: missing key '{k}'")
    vals = {k: chk(where, k, d[k]) for k, chk in _FIELDS.items() if k in d}
    return XiModel(**vals)


def load_xi_model(path: str | Path) -> XiModel:
    """Read and validate an ``xi-model.toml``."""
    return xi_model_from_dict(read_toml(path), str(path))


def save_xi_model(model: XiModel, path: str | Path, header: str = "",
                  force: bool = False) -> Path:
    """Write ``model`` to ``path`` (via ``path.partial``, renamed when complete); ``header``
    lines become TOML comments. An existing file is kept unless ``force``."""
    p = Path(path)
    if p.exists() and not force:
        raise ConfigError(f"{p}: exists, use --force")
    lines = [f"# {line}".rstrip() for line in header.splitlines()]
    text = "\n".join(lines) + ("\n" if lines else "") + dump_toml(model.to_dict())
    tmp = p.with_name(p.name + ".partial")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, p)
    return p
