"""Budgets (``datasets/budgets/*.toml``), format 1: the limits a run must stay within.

Every key is required; ``-1`` means "no limit". An unknown or missing key, a wrong type or
an out-of-range value is a :class:`VerifyError` naming the file, the key and the range.

Time limits are relative: on a noisy shared machine an absolute [ms] limit is
meaningless, so a p95 time per call [ms] (and the total compute time [ms]) is divided by
the median time of a fixed calibration workload measured on the machine that made the
times, while it made them (:func:`replay.log.provenance.calibrate`, stored in the log's
metadata), and the budget limits that ratio. A log without a stored calibration is
divided by the calibration measured when the gate runs, and the gate says so.

``platform`` names the platform file for ``max_energy_j``, relative to the budget file.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from replay.config.scenario import _f, _i, _s
from verify.errors import VerifyError, load_table, validate_table

# budget key -> (summary number it limits, "max" or "min", unit of the message)
CRITERIA: dict[str, tuple[str, str, str]] = {
    "max_vta_calls": ("vta_calls", "max", ""),
    "max_mpc_solves": ("mpc_solves", "max", ""),
    "max_vta_p95_rel": ("vta_p95_ms", "max", "x calibration"),
    "max_mpc_p95_rel": ("mpc_p95_ms", "max", "x calibration"),
    "max_compute_rel": ("compute_total_ms", "max", "x calibration"),
    "max_energy_j": ("energy_j", "max", "J"),
    "min_reduction": ("reduction", "min", ""),
    "max_final_error_px_tracked": ("final_error_px_tracked", "max", "px"),
    "max_lemma2_violations": ("lemma2_violations", "max", ""),
    "max_assumption_violations": ("assumption_violations", "max", ""),
}
NO_LIMIT = -1.0


def _limit(hi: float) -> Callable[..., Any]:
    """A float limit: -1 (no limit) or in [0, hi]."""
    rng = _f(-1.0, hi)

    def check(where: str, key: str, x: Any) -> float:
        v: float = rng(where, key, x)
        if -1.0 < v < 0.0:
            raise VerifyError(f"{where}: key '{key}' = {x!r} is out of range: -1 (no limit) "
                              f"or [0, {hi:g}]")
        return v

    return check


SCHEMA: dict[str, Callable[..., Any]] = {
    "name": _s(),
    "platform": _s(),
    "max_vta_calls": _i(-1, 10**12),
    "max_mpc_solves": _i(-1, 10**12),
    "max_vta_p95_rel": _limit(1e9),
    "max_mpc_p95_rel": _limit(1e9),
    "max_compute_rel": _limit(1e12),
    "max_energy_j": _limit(1e12),
    "min_reduction": _limit(1.0),
    "max_final_error_px_tracked": _limit(1e6),
    "max_lemma2_violations": _i(-1, 10**12),
    "max_assumption_violations": _i(-1, 10**12),
}


@dataclass(frozen=True)
class Budget:
    name: str
    platform: Path  # platform file, resolved against the budget file's directory
    limits: dict[str, float]  # CRITERIA key -> limit (-1: no limit)
    path: str = ""


@dataclass(frozen=True)
class Criterion:
    """One budget criterion evaluated on one log."""

    log: str
    name: str
    value: float
    limit: float
    passed: bool
    message: str
    calibration: str = ""  # which calibration a relative time was divided by ("" = none)


#: old key -> new key, still accepted (``max_final_error_px`` limited the tracked error)
ALIASES = {"max_final_error_px": "max_final_error_px_tracked"}


def budget_from_dict(d: Mapping[str, Any], where: str, base: Path | None = None) -> Budget:
    """Validate plain data into a :class:`Budget` (:class:`VerifyError` on any fault).
    An old key of :data:`ALIASES` is read as its new name (both at once is an error)."""
    d = dict(d)
    for old, new in ALIASES.items():
        if old in d:
            if new in d:
                raise VerifyError(f"{where}: keys '{old}' and '{new}' both given ('{old}' is "
                                  f"the old name of '{new}')")
            d[new] = d.pop(old)
    v = validate_table(d, SCHEMA, where)
    plat = (base or Path(".")) / v["platform"]
    return Budget(name=v["name"], platform=plat,
                  limits={k: float(v[k]) for k in CRITERIA}, path=where)


def load_budget(path: str | Path) -> Budget:
    """Read and validate a budget file."""
    p = Path(path)
    return budget_from_dict(load_table(p), str(p), p.parent)


def _value(key: str, numbers: Mapping[str, float], calibration_ms: float) -> float:
    src, _, unit = CRITERIA[key]
    v = float(numbers.get(src, float("nan")))
    return v / calibration_ms if unit == "x calibration" else v


def evaluate(
    budget: Budget, name: str, summary_numbers: Mapping[str, float], calibration_ms: float,
    calibration: str = "",
) -> list[Criterion]:
    """Every criterion of the budget on one log's summary numbers. Times [ms] are divided
    by ``calibration_ms`` (described by ``calibration``, e.g. "the log's"); a limit of -1
    passes ("no limit"); a limited number that was not measured (missing or NaN) fails."""
    out = []
    for key, (_, kind, unit) in CRITERIA.items():
        lim = budget.limits[key]
        val = _value(key, summary_numbers, calibration_ms)
        u = f" {unit}" if unit else ""
        if lim == NO_LIMIT:
            ok, msg = True, f"{val:.4g}{u} (no limit)"
        elif not np.isfinite(val):
            ok, msg = False, f"not measured (limit {lim:.4g}{u})"
        else:
            ok = val <= lim if kind == "max" else val >= lim
            rel = "<=" if kind == "max" else ">="
            msg = f"{val:.4g}{u} {'within' if ok else 'EXCEEDS'} {rel} {lim:.4g}{u}"
        cal = calibration if unit == "x calibration" else ""
        out.append(Criterion(log=name, name=key, value=val, limit=lim, passed=ok, message=msg,
                             calibration=cal))
    return out
