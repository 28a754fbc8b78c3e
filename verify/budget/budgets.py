"""Budgets (``datasets/budgets/*.toml``), format 1: the limits a run must stay within.

Every key is required; ``-1`` means "no limit". An unknown or missing key, a wrong type or
an out-of-range value is a :class:`VerifyError` naming the file, the key and the range
(:mod:`replay.config.validate`, the layer of every file a user writes).

Time limits are relative: on a noisy shared machine an absolute [ms] limit is
meaningless, so a p95 time per call [ms] (and the total compute time [ms]) is divided by
the median time of a fixed calibration workload measured on the machine that made the
times, while it made them (:func:`replay.log.provenance.calibrate`, stored in the log's
metadata), and the budget limits that ratio. A log without a stored calibration is
divided by the calibration measured when the gate runs, and the gate says so.

``platform`` names the platform file for ``max_energy_j``, relative to the budget file.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import annotated_types as at
import numpy as np
from pydantic import Field, ValidationInfo, field_validator

from replay.config.validate import Table, key_error
from verify.errors import VerifyError, file_from_dict, load_file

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


Count = Annotated[int, Field(ge=-1, le=10**12)]  # -1: no limit


class BudgetFile(Table):
    """A budget file (format 1) as written; :class:`Budget` is the record. A float limit
    is -1 (no limit) or in [0, hi]."""

    name: str
    platform: str  # the platform file, relative to the budget file
    max_vta_calls: Count
    max_mpc_solves: Count
    max_vta_p95_rel: float = Field(ge=-1.0, le=1e9)
    max_mpc_p95_rel: float = Field(ge=-1.0, le=1e9)
    max_compute_rel: float = Field(ge=-1.0, le=1e12)
    max_energy_j: float = Field(ge=-1.0, le=1e12)  # [J]
    min_reduction: float = Field(ge=-1.0, le=1.0)
    max_final_error_px_tracked: float = Field(ge=-1.0, le=1e6)  # [px]
    max_lemma2_violations: Count
    max_assumption_violations: Count

    @field_validator("max_vta_p95_rel", "max_mpc_p95_rel", "max_compute_rel", "max_energy_j",
                     "min_reduction", "max_final_error_px_tracked")
    @classmethod
    def _no_limit_or_positive(cls, v: float, info: ValidationInfo) -> float:
        if -1.0 < v < 0.0:
            hi = next(m.le for m in cls.model_fields[str(info.field_name)].metadata
                      if isinstance(m, at.Le))
            raise key_error(f"is out of range: -1 (no limit) or [0, {hi:g}]")
        return v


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


def budget_from_dict(d: Mapping[str, object], where: str, base: Path | None = None) -> Budget:
    """Validate plain data into a :class:`Budget` (:class:`VerifyError` on any fault).
    An old key of :data:`ALIASES` is read as its new name (both at once is an error)."""
    d = dict(d)
    for old, new in ALIASES.items():
        if old in d:
            if new in d:
                raise VerifyError(f"{where}: keys '{old}' and '{new}' both given ('{old}' is "
                                  f"the old name of '{new}')")
            d[new] = d.pop(old)
    return _record(file_from_dict(d, BudgetFile, where), where, base)


def _record(v: BudgetFile, where: str, base: Path | None) -> Budget:
    return Budget(name=v.name, platform=(base or Path(".")) / v.platform,
                  limits={k: float(getattr(v, k)) for k in CRITERIA}, path=where)


def load_budget(path: str | Path) -> Budget:
    """Read and validate a budget file."""
    p = Path(path)
    return _record(load_file(p, BudgetFile), str(p), p.parent)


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
            shown = f"{val:.4g}{u}" if np.isfinite(val) else "not measured"
            ok, msg = True, f"{shown} (no limit)"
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
