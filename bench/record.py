"""Recorder benchmarks: the PyBullet render of one 640x480 frame (``SimPlant.observe``).

``bench_render`` measures the median wall time of ``observe()`` (render + image noise +
truth) over 30 frames on the paper scenario, after 3 warm-up frames, with the renderer
"auto" picks (EGL if it works); ``bench_render_tiny`` does the same with TinyRenderer.
"""

from __future__ import annotations

import statistics
import time
from pathlib import Path
from typing import Any

from replay.config import load_scenario

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = ROOT / "datasets" / "scenarios" / "paper.toml"
FRAMES = 30
WARMUP = 3


def _median_observe_ms(renderer: str) -> tuple[float, str]:
    """Median ``observe()`` time [ms] at 640x480 and the renderer actually used."""
    from sim_recorder.world import SimPlant

    sc = load_scenario(SCENARIO).replace(camera={"width": 640, "height": 480})
    with SimPlant(sc, renderer) as plant:
        for k in range(WARMUP):
            plant.observe(k, True)
        times = []
        for k in range(FRAMES):
            t0 = time.perf_counter()
            plant.observe(k, True)
            times.append((time.perf_counter() - t0) * 1e3)
        return statistics.median(times), plant.renderer


def bench_render() -> list[dict[str, Any]]:
    """Rows: median render time per 640x480 frame [ms] and the renderer (1 = EGL)."""
    ms, used = _median_observe_ms("auto")
    return [
        {"name": "render_ms_640x480", "value": ms, "unit": "ms"},
        {"name": "renderer", "value": 1.0 if used == "egl" else 0.0, "unit": "egl"},
    ]


def bench_render_tiny() -> list[dict[str, Any]]:
    """Row: median TinyRenderer time per 640x480 frame [ms]."""
    ms, _ = _median_observe_ms("tiny")
    return [{"name": "render_ms_640x480_tiny", "value": ms, "unit": "ms"}]


def bench_record() -> list[dict[str, Any]]:
    """The suite ``bench/run.py`` calls: both render benchmarks."""
    return bench_render() + bench_render_tiny()


if __name__ == "__main__":
    for row in bench_record():
        print(f"{row['name']:28s} {row['value']:10.2f} {row['unit']}")
