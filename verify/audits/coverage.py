"""What a feature source covers, for the constraints audit and the phase table: how many
steps were tracked, where each feature left the image bounds (7) or was lost by the
tracker, the final error and the first entry into E and E_f, and the texts that say so.

Rules (issue 9, section 4): a figure computed from fewer than all steps says how many;
a step that never came is "never" (NaN in ``numbers``, null in JSON), never -1; no text
prints ``nan``. Features are numbered 1..n in the texts, as in the paper.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from replay.types import F64
from verify.history import AuditInput

NAN = float("nan")


@dataclass(frozen=True)
class Coverage:
    """One feature source of one history.

    ``tracked``: steps where every feature is finite; ``final_step``/``final_error_px``:
    the last of them and its RMS error over the 2n coordinates [px] (None/NaN when there
    is none); ``out_steps``: steps with a feature out of the bounds (7); ``left``: per
    feature, the first step it was out of the bounds (None: it never was); ``lost``: per
    feature, the step from which the tracker never found it again (None: found at the
    end); ``enter``: first step in E and E_f (None: never), ``stays``: in it from there
    on (lost frames skipped)."""

    label: str
    steps: int
    tracked: int
    final_step: int | None
    final_error_px: float
    out_steps: tuple[int, ...]
    left: tuple[int | None, ...]
    lost: tuple[int | None, ...]
    enter: dict[str, int | None]
    stays: dict[str, bool]

    @property
    def target_lost(self) -> bool:
        """The target left the image bounds, or the tracker lost a feature for good."""
        return any(k is not None for k in self.left + self.lost)


def _out_of_bounds(inp: AuditInput, feats: F64) -> np.ndarray:
    """(steps, n) True where feature i is outside the image bounds (7) (NaN: not out)."""
    m = inp.scenario.mpc
    u, v = feats[:, 0::2], feats[:, 1::2]
    with np.errstate(invalid="ignore"):
        return np.asarray((u < m.u_bounds[0]) | (u > m.u_bounds[1]) | (v < m.v_bounds[0])
                          | (v > m.v_bounds[1]))


def _lost_from(inp: AuditInput, feats: F64) -> tuple[int | None, ...]:
    """Per feature, the first step of the run of untracked steps that ends the history.
    When the source has features only at triggers (a real robot's trace), only the
    triggered steps count as attempts."""
    found = np.isfinite(feats[:, 0::2]) & np.isfinite(feats[:, 1::2])
    trig = np.zeros(inp.steps, dtype=bool)
    trig[list(inp.triggers)] = True
    attempts = np.flatnonzero(trig if not found[~trig].any() else np.ones(inp.steps, bool))
    out: list[int | None] = []
    for i in range(found.shape[1]):
        seen = attempts[found[attempts, i]]
        after = attempts[attempts > seen[-1]] if seen.size else attempts
        out.append(int(after[0]) if after.size else None)
    return tuple(out)


def coverage(inp: AuditInput, label: str, feats: F64) -> Coverage:
    """The :class:`Coverage` of ``feats`` (steps, 2n) [px] from source ``label``."""
    t = inp.scenario.trigger
    e = feats - np.asarray(inp.scenario.target.desired_features)
    ok = np.flatnonzero(np.all(np.isfinite(e), axis=1))
    out = _out_of_bounds(inp, feats)
    left = tuple(int(np.argmax(out[:, i])) if out[:, i].any() else None
                 for i in range(out.shape[1]))
    lost = _lost_from(inp, feats) if label == "tracked" else (None,) * out.shape[1]
    norm = np.linalg.norm(e[ok], axis=1)
    enter: dict[str, int | None] = {}
    stays: dict[str, bool] = {}
    for name, inside in (("E", norm <= t.eps0),
                         ("Ef", inp.scenario.mpc.p * norm**2 <= t.alpha_ef)):
        first = int(np.argmax(inside)) if inside.any() else None
        enter[name] = int(ok[first]) if first is not None else None
        stays[name] = first is not None and bool(inside[first:].all())
    final = int(ok[-1]) if ok.size else None
    err = float(np.sqrt(np.mean(e[final] ** 2))) if final is not None else NAN
    return Coverage(label, inp.steps, int(ok.size), final, err,
                    tuple(int(k) for k in np.flatnonzero(out.any(axis=1))), left, lost,
                    enter, stays)


def step_number(k: int | None) -> float:
    """A step for ``numbers``: NaN (null in JSON) for never."""
    return NAN if k is None else float(k)


def fmt(x: float, spec: str = ".3g", unit: str = "") -> str:
    """A figure for a text: ``n/a`` when it is not finite."""
    return f"{x:{spec}}{unit}" if math.isfinite(x) else "n/a"


def of_steps(c: Coverage) -> str:
    """``""`` when every step has every feature, else ``"every feature on K of N steps"``."""
    return "" if c.tracked == c.steps else f"every feature on {c.tracked} of {c.steps} steps"


def _features(ks: dict[int, int]) -> str:
    """``{feature: step}`` as ``"feature 1 (step 4)"`` or ``"features 1 (step 4), 2 (step
    5)"``."""
    parts = [f"{i} (step {k})" for i, k in sorted(ks.items())]
    return ("feature " if len(parts) == 1 else "features ") + ", ".join(parts)


def loss_text(covs: list[Coverage]) -> str:
    """Where the target was lost, or ``""``: per source, the step each feature left the
    image bounds (7), and the step from which the tracker never found it again."""
    parts = []
    for c in covs:
        left = {i + 1: k for i, k in enumerate(c.left) if k is not None}
        lost = {i + 1: k for i, k in enumerate(c.lost) if k is not None}
        if left:
            parts.append(f"{_features(left)} left the image bounds (7) ({c.label})")
        if lost:
            parts.append(f"the tracker lost {_features(lost)} for good")
    return "target lost: " + ", ".join(parts) if parts else ""


def final_text(c: Coverage) -> str:
    """The final error of one source, saying from which step when it is not the last."""
    if c.final_step is None:
        return f"no final error ({c.label}): no step with every feature"
    text = f"final error {c.final_error_px:.3g} px RMS ({c.label})"
    if c.final_step != c.steps - 1:
        text += f" at step {c.final_step}, the last with every feature"
    return text


def entry_text(c: Coverage) -> str:
    """``"entered E at step K (source)"`` or ``"never entered E (source)"``."""
    k = c.enter["E"]
    return f"never entered E ({c.label})" if k is None else f"entered E at step {k} ({c.label})"
