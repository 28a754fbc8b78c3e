"""A synthetic run history (built by hand) and helpers shared by the log tests."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from replay.log import LogWriter
from replay.se3 import pose_matrix
from replay.types import (
    Applied,
    Decision,
    Event,
    EventKind,
    Plan,
    StepRecord,
    TrackResult,
    TriggerTerms,
    Truth,
)

W, H, F = 160, 120, 200.0
N = 6
DT_NS = 50_000_000
SCENARIO = 'format = 1\nname = "synthetic"\n\n[camera]\nwidth = 160\nheight = 120\n'
URDF = b"<robot name='youbot'/>"
JOINTS = ("wheel_fl", "wheel_fr", "wheel_bl", "wheel_br", "arm_1")


def _image(k: int, rng: np.random.Generator) -> np.ndarray:
    """A 120x160 BGR frame: a gradient, a moving square and some noise."""
    y, x = np.mgrid[0:H, 0:W]
    img = np.stack([(x + k) % 256, (y * 2) % 256, (x + y) % 256], axis=2).astype(np.uint8)
    img[40:60, 20 + k : 40 + k] = (0, 0, 255)
    img[rng.random((H, W)) < 0.02] = 255
    return img


def make_history(steps: int = 30, seed: int = 0) -> list[tuple[StepRecord, np.ndarray | None]]:
    """~30 steps, a trigger every 3 steps with track, plan and decision (with terms)."""
    rng = np.random.default_rng(seed)
    out: list[tuple[StepRecord, np.ndarray | None]] = []
    for k in range(steps):
        trig = k % 3 == 0
        t_ns = k * DT_NS
        truth = None
        if k != 7:
            t_wc = pose_matrix([0.1 * k, -0.2, 0.5, 0.01 * k, 0.3, -0.2])
            truth = Truth(rng.normal(0, 50, 8), rng.uniform(0.5, 2.0, 4), t_wc, np.eye(4))
        applied = None
        if k != 11:
            applied = Applied(
                achieved=rng.normal(0, 0.1, 6),
                joint_names=JOINTS,
                joint_positions=rng.normal(0, 1, 5),
                joint_velocities=rng.normal(0, 1, 5),
                power_w=float(rng.uniform(0, 30)) if k % 2 else None,
            )
        events: tuple[Event, ...] = ()
        if k == 4:  # a foreign kind, a known one, a detail with ": ", a kind with ":"
            events = (Event("frame_missing"), Event(EventKind.BAD_IMAGE, "decode failed"),
                      Event("a", "b: c"), Event("colon:nospace"))
        if k == 5:
            events = (Event("odd", ""),)  # an empty detail is not no detail
        command = rng.normal(0, 0.2, 6)
        rec = StepRecord(
            k=k,
            t_ns=t_ns,
            triggered=trig,
            command=command,
            received=None if k % 4 == 1 else 0.8 * command,  # a real robot's twist topic
            applied=applied,
            truth=truth,
            decode_ms=float(rng.uniform(1, 3)) if trig else 0.0,
            events=events,
        )
        if trig:
            feats = rng.normal(0, 60, 8)
            valid = (True, True, k % 2 == 0, True)
            if not valid[2]:
                feats[4:6] = np.nan
            track = TrackResult(feats, valid, "ok" if all(valid) else "partial", 0.6, 0.55)
            plan = Plan(
                inputs=rng.normal(0, 0.1, (N, 6)),
                states=rng.normal(0, 50, (N + 1, 8)),
                cost=float(rng.uniform(0, 1e4)),
                cost_nominal=float("nan") if k == 9 else float(rng.uniform(0, 1e4)),
                success=k != 9,
                status="Solve_Succeeded" if k != 9 else "shifted",
                iterations=int(rng.integers(1, 30)),
                solve_ms=2.2,
                cpu_ms=2.1,
                terminal_active=k % 2 == 0,
                terminal_met=True,
                terminal_value=float(rng.uniform(0, 5)),
                fallback="" if k != 9 else "shifted",
                backend="sqpmethod-qrqp",
            )
            margin = tuple(float(v) for v in rng.normal(0, 1, N - 1))
            terms = None
            if k != 12:
                terms = TriggerTerms(
                    d=tuple(range(1, N)),
                    l_q=tuple(float(v) for v in rng.uniform(0, 1, N - 1)),
                    l_s=tuple(float(v) for v in rng.uniform(0, 1, N - 1)),
                    l_p=tuple(float(v) for v in rng.uniform(0, 1, N - 1)),
                    ce_term=tuple(float(v) for v in rng.uniform(0, 1, N - 1)),
                    rhs=tuple(float(v) for v in rng.uniform(0, 1, N - 1)),
                    margin=margin,
                    holds=tuple(m >= 0 for m in margin),
                )
            decision = Decision(3, "self", True, 4, 2, 1, terms)
            measured = np.where(np.isnan(feats), 0.5, feats)
            depths = None if k == 15 else rng.uniform(0.5, 2.0, 4)
            rec = dataclasses.replace(
                rec, track=track, plan=plan, decision=decision, measured=measured, depths=depths
            )
        image = None if k == 8 else _image(k, rng)
        out.append((rec, image))
    return out


def write_log(
    path: Path,
    history: list[tuple[StepRecord, np.ndarray | None]],
    image_format: str = "png",
    extra_meta: dict[str, str] | None = None,
    **kw: Any,
) -> Path:
    """Write ``history`` to ``path`` and return it; ``extra_meta``: more metadata keys (what
    the run's scenario asks the writer to publish)."""
    meta = {"scenario_toml": SCENARIO, "scenario": "synthetic", "seed": "0", "policy": "self"}
    meta |= extra_meta or {}
    with LogWriter(
        path,
        meta=meta,
        attachments={"youbot.urdf": URDF},
        image_format=image_format,
        width=W,
        height=H,
        focal_px=F,
        **kw,
    ) as w:
        for rec, img in history:
            w.add_step(rec, img)
    return path


def same(a: Any, b: Any, where: str = "") -> None:
    """Fail unless ``a`` and ``b`` are equal field by field (floats exact, NaN == NaN)."""
    if dataclasses.is_dataclass(a) and not isinstance(a, type):
        if type(a) is not type(b):
            pytest.fail(f"{where}: {type(a).__name__} vs {type(b).__name__}")
        for f in dataclasses.fields(a):
            same(getattr(a, f.name), getattr(b, f.name), f"{where}.{f.name}")
    elif isinstance(a, np.ndarray):
        if not isinstance(b, np.ndarray) or a.shape != b.shape or b.dtype != np.float64:
            pytest.fail(f"{where}: {a!r} vs {b!r}")
        if not np.array_equal(a.astype(np.float64), b, equal_nan=True):
            pytest.fail(f"{where}: arrays differ {a} vs {b}")
    elif isinstance(a, tuple):
        if not isinstance(b, tuple) or len(a) != len(b):
            pytest.fail(f"{where}: {a!r} vs {b!r}")
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            same(x, y, f"{where}[{i}]")
    elif isinstance(a, float) and math.isnan(a):
        if not (isinstance(b, float) and math.isnan(b)):
            pytest.fail(f"{where}: nan vs {b!r}")
    elif a != b or type(a) is not type(b):
        pytest.fail(f"{where}: {a!r} ({type(a).__name__}) vs {b!r} ({type(b).__name__})")


@pytest.fixture(scope="session")
def history() -> list[tuple[StepRecord, np.ndarray | None]]:
    return make_history()


@pytest.fixture(scope="session")
def png_log(tmp_path_factory: pytest.TempPathFactory, history: Any) -> Path:
    """A complete PNG log of the synthetic history, with small chunks (several per file)."""
    return write_log(tmp_path_factory.mktemp("log") / "run.mcap", history, chunk_size=64 * 1024)


@pytest.fixture
def same_fn() -> Callable[..., None]:
    return same


@pytest.fixture
def write_fn() -> Callable[..., Path]:
    return write_log
