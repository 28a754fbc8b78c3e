"""Budgets (``datasets/budgets/*.toml``), format 1: the limits a run must stay within.

Every key is required; ``-1`` means "no limit". An unknown or missing key, a wrong type or
an out-of-range value is a :class:`VerifyError` naming the file, the key and the range.

Time limits are relative: on a noisy shared machine an absolute [ms] limit is
meaningless, so a p95 time per call [ms] (and the total compute time [ms]) is divided by
the median time of a fixed calibration workload measured on the same machine in the same
run (:func:`calibrate`), and the budget limits that ratio.

``platform`` names the platform file for ``max_energy_j``, relative to the budget file.
"""

from __future__ import annotations

import statistics
import time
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
    "max_final_error_px": ("final_error_px", "max", "px"),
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
    "max_final_error_px": _limit(1e6),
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


def budget_from_dict(d: Mapping[str, Any], where: str, base: Path | None = None) -> Budget:
    """Validate plain data into a :class:`Budget` (:class:`VerifyError` on any fault)."""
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
    budget: Budget, name: str, summary_numbers: Mapping[str, float], calibration_ms: float
) -> list[Criterion]:
    """Every criterion of the budget on one log's summary numbers. Times [ms] are divided
    by ``calibration_ms``; a limit of -1 passes ("no limit"); a limited number that was not
    measured (missing or NaN) fails."""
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
        out.append(Criterion(log=name, name=key, value=val, limit=lim, passed=ok, message=msg))
    return out


def _kernel(m: np.ndarray) -> float:
    """The fixed workload, single-threaded like the pipeline: 1000 small (8x6) numpy
    products (the size of the model's ops) and a 20000-step pure-python loop. (A 200x200
    matmul chain was tried and dropped: multithreaded BLAS on a shared machine made its
    spread 20x its median.)"""
    x = np.ones(6)
    for _ in range(1000):
        x = np.tanh(m.T @ (m @ x) * 0.1)
    acc = 0
    for i in range(20_000):
        acc += i * i % 7
    return float(x[0]) + acc


def calibrate(reps: int = 30) -> dict[str, float]:
    """Time the fixed workload ``reps`` times (after one warm-up) on this machine [ms]:
    median (the unit of the relative time limits), min, max and the relative spread
    ``(max - min) / median``."""
    a = np.random.default_rng(0).standard_normal((8, 6))
    _kernel(a)
    ts = []
    for _ in range(max(reps, 1)):
        t0 = time.perf_counter()
        _kernel(a)
        ts.append((time.perf_counter() - t0) * 1000.0)
    med = statistics.median(ts)
    return {"median_ms": med, "min_ms": min(ts), "max_ms": max(ts),
            "spread_rel": (max(ts) - min(ts)) / med, "reps": float(len(ts))}
