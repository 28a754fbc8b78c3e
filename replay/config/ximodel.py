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

- ``residual = "parts"`` (optional): ``xi_bar(s, V)`` is the sum of a depth-error term
  (``depth_rel``: the bound of ``|z_model / z_true - 1|``), an actuation term
  (``twist_error`` = ``(w0, w1, w2)``: ``||V_true - V_model|| <= w0 + w1 ||V|| + w2 ||V||^2``
  [m/s, rad/s], the shortfall ``w1`` and what the robot does unasked, ``w0``) and the remainder
  ``xi0 + k1 ||V|| + k2 ||V||^2``; :mod:`replay.stack.residual` evaluates it. Without it
  (``"norm"``) ``xi_bar`` is the remainder's formula alone, one fit over everything.
- ``view_border``, ``view_size``, ``eps_view`` (optional): ``eps_trk`` by view, a table
  over bins of the features' smallest distance to the bounds (7) and of their apparent
  size (lower bin edges [px]; ``eps_view`` row-major, one row per border bin, negative
  where the calibration had no data: such a bin takes the table's largest figure).

- ``envelope`` (optional): the ranges the model was calibrated on (tracked error, ``||V||``,
  the features' distance to the image bounds (7), their apparent size, the depth); outside
  them the certified policy grants no skip (:meth:`Envelope.outside`).

Pixel quantities are for images ``width`` px wide; :meth:`XiModel.scaled` gives the model
at another width (every coefficient times ``width' / width``, as ``stibvs-record --width``
scales the scenario).
"""

from __future__ import annotations

import hashlib
import itertools
import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
from pydantic import Field, model_validator

from replay.config.validate import (
    FORMAT,
    Table,
    TomlTable,
    dump_toml,
    file_error,
    load_model,
    model_from_dict,
)
from replay.errors import ConfigError

SOURCES = ("truth", "growth")
#: the keys written only where they differ from these defaults (:meth:`XiModel.to_dict`)
OPTIONAL: dict[str, object] = {"envelope": (), "v_real": (), "residual": "norm",
                               "depth_rel": 0.0, "twist_error": (), "view_border": (),
                               "view_size": (), "eps_view": ()}


@dataclass(frozen=True)
class Envelope:
    """The calibration envelope of a model: the ranges its training data covered (stored in
    the model as the list ``envelope`` = :attr:`values`)."""

    error_px: float  # largest tracked error ||s - s*|| [px]
    v_norm: float  # largest ||V|| of an input
    border_px: float  # smallest feature distance to the bounds (7) [px]
    size_px: tuple[float, float]  # apparent size: RMS distance to the centroid [px]
    depth_m: tuple[float, float]  # the model depths' range [m]

    @property
    def values(self) -> tuple[float, ...]:
        return (self.error_px, self.v_norm, self.border_px, *self.size_px, *self.depth_m)

    @classmethod
    def from_values(cls, x: tuple[float, ...]) -> Envelope:
        return cls(x[0], x[1], x[2], (x[3], x[4]), (x[5], x[6]))

    def outside(self, error_px: float, v_norm: float, border_px: float, size_px: float,
                depth_m: tuple[float, float]) -> str:
        """Which range a state and plan leave ("" when inside all)."""
        checks = (("error", error_px <= self.error_px, f"{error_px:.4g} > {self.error_px:.4g} px"),
                  ("||V||", v_norm <= self.v_norm, f"{v_norm:.4g} > {self.v_norm:.4g}"),
                  ("border", border_px >= self.border_px,
                   f"{border_px:.4g} < {self.border_px:.4g} px"),
                  ("size", self.size_px[0] <= size_px <= self.size_px[1],
                   f"{size_px:.4g} not in [{self.size_px[0]:.4g}, {self.size_px[1]:.4g}] px"),
                  ("depth", self.depth_m[0] <= depth_m[0] and depth_m[1] <= self.depth_m[1],
                   f"[{depth_m[0]:.3g}, {depth_m[1]:.3g}] not in [{self.depth_m[0]:.3g}, "
                   f"{self.depth_m[1]:.3g}] m"))
        return "; ".join(f"{name} {why}" for name, ok, why in checks if not ok)

    def scaled(self, f: float) -> Envelope:
        """The envelope with every pixel figure times ``f``."""
        return Envelope(self.error_px * f, self.v_norm, self.border_px * f,
                        (self.size_px[0] * f, self.size_px[1] * f), self.depth_m)


class XiModel(Table):
    """``eps_trk`` and ``xi_bar(V)`` (see the module docstring); all [px] at ``width``.
    Validated like every file we read (:mod:`replay.config.validate`)."""

    eps_trk: float = Field(ge=0.0, le=1e4)  # tracker error bound [px]
    xi0: float = Field(ge=0.0, le=1e4)  # xi_bar at V = 0 [px]
    k1: float = Field(ge=0.0, le=1e6)  # [px per unit ||V||]
    k2: float = Field(ge=0.0, le=1e6)  # [px per unit ||V||^2]
    width: int = Field(ge=16, le=8192)  # image width the pixel figures are for [px]
    quantile: float = Field(default=0.999, gt=0.0, le=1.0)  # training quantile the fit covers
    margin: float = Field(default=0.0, ge=0.0, le=100.0)  # relative margin on top of the fit
    source: Literal["truth", "growth"] = "truth"  # ground truth, or j-step error growth
    eps_trk_goal: float = Field(default=-1.0, ge=-1.0, le=1e4)  # bound near the goal; < 0: none
    goal_radius: float = Field(default=0.0, ge=0.0, le=1e4)  # eps_trk_goal's region [px]
    # the calibration envelope (Envelope.values: error [px], ||V||, border [px], size
    # [px] min and max, depth [m] min and max); (): no guard
    envelope: tuple[float, ...] = ()
    # the realisable input box fitted with the model (mpc.v_real) [m/s, rad/s]; () none
    v_real: tuple[float, ...] = ()
    # xi_bar from its parts (replay.stack.residual), or one fit of ||V||
    residual: Literal["norm", "parts"] = "norm"
    depth_rel: float = Field(default=0.0, ge=0.0, le=10.0)  # |z_model / z_true - 1| bound
    # ||V_true - V|| <= w0 + w1 ||V|| + w2 ||V||^2: (w0, w1, w2); (): none
    twist_error: tuple[float, ...] = ()
    # eps_trk by view: lower edges of the border [px] and size [px] bins, the table [px]
    view_border: tuple[float, ...] = ()
    view_size: tuple[float, ...] = ()
    eps_view: tuple[float, ...] = ()

    @model_validator(mode="before")
    @classmethod
    def _format(cls, data: object) -> object:
        """A scenario's embedded ``[xi_model]`` table may carry the file's ``format`` key."""
        if isinstance(data, dict) and "format" in data:
            data = dict(data)
            fmt = data.pop("format")
            if isinstance(fmt, bool) or fmt != FORMAT:
                raise file_error(f"xi model: key 'format' = {fmt!r}, only format {FORMAT} "
                                 "is known")
        return data

    @property
    def calibration(self) -> Envelope | None:
        """The calibration envelope, or None when the model carries none."""
        return Envelope.from_values(self.envelope) if self.envelope else None

    @model_validator(mode="after")
    def _envelope_size(self) -> XiModel:
        if self.envelope and len(self.envelope) != 7:
            raise file_error(f"xi model: key 'envelope' must hold 7 numbers, got "
                             f"{len(self.envelope)}")
        if self.v_real and len(self.v_real) != 6:
            raise file_error(f"xi model: key 'v_real' must hold 6 bounds, got {len(self.v_real)}")
        if self.twist_error and (len(self.twist_error) != 3
                                 or not all(0.0 <= x <= 1e4 for x in self.twist_error)):
            raise file_error("xi model: key 'twist_error' must hold 3 numbers in [0, 1e4], got "
                             f"{list(self.twist_error)}")
        nb, ns = len(self.view_border), len(self.view_size)
        if len(self.eps_view) != nb * ns or (self.eps_view and nb * ns == 0):
            raise file_error(f"xi model: key 'eps_view' must hold len(view_border) x "
                             f"len(view_size) = {nb} x {ns} numbers, got {len(self.eps_view)}")
        for key in ("view_border", "view_size"):
            edges = getattr(self, key)
            if any(b <= a for a, b in itertools.pairwise(edges)):
                raise file_error(f"xi model: key {key!r} must be increasing, got {list(edges)}")
        if any(x > 1e4 for x in self.eps_view):
            raise file_error("xi model: key 'eps_view' holds a figure above 1e4 px")
        return self

    def tracker_bound(self, error_px: float) -> float:
        """``beta_0`` [px] for a state whose tracked error is ``error_px``."""
        if self.eps_trk_goal >= 0.0 and error_px <= self.goal_radius:
            return self.eps_trk_goal
        return self.eps_trk

    def view_bound(self, border_px: float, size_px: float) -> float:
        """``eps_trk`` [px] of the view table's bin of (border, size) [px]: the last bin
        whose lower edges are at or below them (the first where below every edge); the
        table's largest figure where the bin had no data; ``eps_trk`` without a table."""
        if not self.eps_view:
            return self.eps_trk
        i = max(0, int(np.searchsorted(self.view_border, border_px, side="right")) - 1)
        j = max(0, int(np.searchsorted(self.view_size, size_px, side="right")) - 1)
        x = self.eps_view[i * len(self.view_size) + j]
        return x if x >= 0.0 else self.tracker_bound_max

    @property
    def tracker_bound_max(self) -> float:
        """The largest tracker bound the model gives anywhere [px]."""
        return max(self.eps_trk, self.eps_trk_goal, *self.eps_view)

    def twist_error_bound(self, v_norm: float) -> float:
        """``w0 + w1 ||V|| + w2 ||V||^2`` [m/s, rad/s]: the bound of the realised twist's
        error (0 without ``twist_error``)."""
        if not self.twist_error:
            return 0.0
        w0, w1, w2 = self.twist_error
        return w0 + w1 * v_norm + w2 * v_norm * v_norm

    def xi_bar(self, v_norm: float) -> float:
        """``xi_bar(V) = xi0 + k1 ||V|| + k2 ||V||^2`` [px] for ``v_norm = ||V||``."""
        return self.xi0 + self.k1 * v_norm + self.k2 * v_norm * v_norm

    def scaled(self, width: int) -> XiModel:
        """The model for images ``width`` px wide (every pixel figure times the ratio)."""
        if width == self.width:
            return self
        f = width / self.width
        goal = self.eps_trk_goal * f if self.eps_trk_goal >= 0.0 else self.eps_trk_goal
        return self.model_copy(update={
            "eps_trk": self.eps_trk * f, "xi0": self.xi0 * f, "k1": self.k1 * f,
            "k2": self.k2 * f, "width": width, "eps_trk_goal": goal,
            "goal_radius": self.goal_radius * f,
            "envelope": self.calibration.scaled(f).values if self.calibration else (),
            "view_border": tuple(x * f for x in self.view_border),
            "view_size": tuple(x * f for x in self.view_size),
            "eps_view": tuple(x * f if x >= 0.0 else x for x in self.eps_view)})

    def to_dict(self) -> TomlTable:
        """Plain TOML-able data (format 1); the optional keys only where they differ from
        their defaults (so the digest of a model without them is unchanged)."""
        d = self.model_dump(exclude=set(OPTIONAL))
        for key, default in OPTIONAL.items():
            value = getattr(self, key)
            if value != default:
                d[key] = list(value) if isinstance(value, tuple) else value
        return {"format": FORMAT, **d}

    def digest(self) -> str:
        """A short SHA-256 of the model's numbers (names the model in logs)."""
        blob = json.dumps(self.to_dict(), sort_keys=True, separators=(",", ":")).encode()
        return hashlib.sha256(blob).hexdigest()[:16]


def xi_model_from_dict(d: object, where: str) -> XiModel:
    """Validate plain data (a parsed ``xi-model.toml``, or a scenario's ``[xi_model]``
    table, whose ``format`` key is optional) into an :class:`XiModel`; every fault is a
    one-line :class:`ConfigError` naming ``where`` and the key."""
    if isinstance(d, dict) and "format" not in d:
        return model_from_dict(d, XiModel, where, fmt=None)
    return model_from_dict(d, XiModel, where)


def load_xi_model(path: str | Path) -> XiModel:
    """Read and validate an ``xi-model.toml`` (format 1)."""
    return load_model(path, XiModel)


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
