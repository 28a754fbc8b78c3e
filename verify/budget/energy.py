"""Compute statistics and the energy of a run on a target platform.

Energy model (ours; the paper reports trigger counts, not joules). Over a run of
``steps`` steps of ``dt`` [s], ``T = steps dt`` [s]:

- ``vta = busy_w * cpu_scale * sum(TrackResult.ms) / 1000`` [J]: every VTA call, failed
  ones included, at the platform's busy power for its wall time on this machine scaled
  to the platform (``cpu_scale`` = platform time / this machine's time; single-threaded
  pipeline, so a call's wall time is its busy time);
- ``mpc = busy_w * cpu_scale * sum(Plan.solve_ms) / 1000`` [J], likewise for every solve;
- ``monitor = busy_w * cpu_scale * sum(monitor ms) / 1000`` [J]: the event policy's
  per-frame monitor (``StepRecord.monitor``), at its own measured time, apart from the VTA;
- ``idle = idle_w * max(T - t_vta - t_mpc - t_monitor, 0)`` [J]: the processor idles the rest of the
  run (a note is added when the scaled compute does not fit in ``T``: not real time);
- ``locomotion = locomotion_scale * sum(Applied.power_w * dt)`` [J] over the steps where
  the plant logged a power; 0 with a note when none did;
- ``camera = camera_w * T`` [J]: the camera streams the whole run (the self-trigger saves
  tracking and solving, not exposure).

The audit tracking (the tracker on every frame) is not in the records' ``track`` field and
so is never counted. Platform files (``datasets/platforms/*.toml``) are format 1, validated
like scenarios.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pydantic import Field

from replay.config.validate import Table
from replay.types import StepRecord
from verify.errors import file_from_dict, load_file


class Platform(Table):
    """A target platform (a platform file, format 1): powers [W] and the time scale from
    this machine to it."""

    name: str
    busy_w: float = Field(ge=0.0, le=1e4)  # [W]
    idle_w: float = Field(ge=0.0, le=1e4)  # [W]
    cpu_scale: float = Field(gt=0.0, le=1e3)  # platform time / this machine's time
    camera_w: float = Field(ge=0.0, le=1e3)  # [W]
    locomotion_scale: float = Field(ge=0.0, le=1e3)


@dataclass(frozen=True)
class EnergyResult:
    """Energy of one run [J], by component, with the notes on what was assumed."""

    platform: str
    duration_s: float
    compute_s: float  # scaled VTA + MPC time on the platform [s]
    breakdown: dict[str, float]  # vta, mpc, idle, locomotion, camera [J]
    notes: tuple[str, ...] = ()

    @property
    def total_j(self) -> float:
        return float(sum(self.breakdown.values()))


def platform_from_dict(d: Mapping[str, object], where: str) -> Platform:
    """Validate plain data into a :class:`Platform` (:class:`VerifyError` on any fault)."""
    return file_from_dict(d, Platform, where)


def load_platform(path: str | Path) -> Platform:
    """Read and validate a platform file."""
    return load_file(path, Platform)


def _times(x: list[float], prefix: str) -> dict[str, float]:
    a = np.asarray(x, dtype=float)
    nan = float("nan")
    return {
        f"{prefix}_total_ms": float(a.sum()),
        f"{prefix}_p50_ms": float(np.percentile(a, 50)) if a.size else nan,
        f"{prefix}_p95_ms": float(np.percentile(a, 95)) if a.size else nan,
        f"{prefix}_max_ms": float(a.max()) if a.size else nan,
    }


def compute_stats(records: Sequence[StepRecord]) -> dict[str, float]:
    """Counts, totals, p50/p95/max [ms] of the VTA calls (``TrackResult.ms``) and the MPC
    solves (``Plan.solve_ms``); every call counts, failed ones included."""
    vta = [r.track for r in records if r.track is not None]
    mpc = [r.plan for r in records if r.plan is not None]
    mon = [r.monitor for r in records if r.monitor is not None]
    out: dict[str, float] = {
        "steps": float(len(records)),
        "vta_calls": float(len(vta)),
        "vta_failed": float(sum(1 for t in vta if not t.ok)),
        "vta_cpu_total_ms": float(sum(t.cpu_ms for t in vta)),
        "mpc_solves": float(len(mpc)),
        "mpc_failed": float(sum(1 for p in mpc if not p.success)),
        "mpc_cpu_total_ms": float(sum(p.cpu_ms for p in mpc)),
        "monitor_calls": float(len(mon)),
        "monitor_total_ms": float(sum(m.ms for m in mon)),
    }
    out.update(_times([t.ms for t in vta], "vta"))
    out.update(_times([p.solve_ms for p in mpc], "mpc"))
    out["compute_total_ms"] = out["vta_total_ms"] + out["mpc_total_ms"]
    return out


def energy(records: Sequence[StepRecord], platform: Platform, dt: float) -> EnergyResult:
    """The energy model of the module docstring; ``dt`` [s] is the control period."""
    st = compute_stats(records)
    duration = len(records) * dt
    t_vta = platform.cpu_scale * st["vta_total_ms"] / 1000.0
    t_mpc = platform.cpu_scale * st["mpc_total_ms"] / 1000.0
    t_mon = platform.cpu_scale * st["monitor_total_ms"] / 1000.0
    notes: list[str] = []
    if t_vta + t_mpc > duration:
        notes.append(f"scaled compute {t_vta + t_mpc:.3g} s exceeds the run {duration:.3g} s "
                     "(not real time on this platform); idle energy set to 0")
    powers = [r.applied.power_w for r in records
              if r.applied is not None and r.applied.power_w is not None]
    if not powers:
        notes.append("no locomotion power logged: locomotion energy set to 0")
    elif len(powers) < len(records):
        notes.append(f"locomotion power logged on {len(powers)} of {len(records)} steps only")
    breakdown = {
        "vta": platform.busy_w * t_vta,
        "mpc": platform.busy_w * t_mpc,
        "monitor": platform.busy_w * t_mon,
        "idle": platform.idle_w * max(duration - t_vta - t_mpc - t_mon, 0.0),
        "locomotion": platform.locomotion_scale * float(sum(powers)) * dt,
        "camera": platform.camera_w * duration,
    }
    return EnergyResult(platform=platform.name, duration_s=duration,
                        compute_s=t_vta + t_mpc + t_mon, breakdown=breakdown, notes=tuple(notes))
