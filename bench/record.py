"""Recorder benchmarks: the PyBullet render of one 640x480 frame (``SimPlant.observe``).

``bench_render`` measures the median wall time of ``observe()`` (render + image noise +
truth) over 30 frames on the paper scenario, after 3 warm-up frames, with the renderer
"auto" picks (EGL if it works); ``bench_render_tiny`` does the same with TinyRenderer.

``bench_record_fps`` times a whole ``record()`` of the paper scenario at 640x480
(``RECORD_STEPS`` steps, policy self, the recorder's default frames: raw mono8):
``record_fps`` = steps / wall seconds of the call (plant start-up, reference frame, log
finish and fsync included), the renderer, and the per-frame stages of that run: the
medians of render (``getCameraImage`` without segmentation mask + the RGBA->BGR copy),
image disturbance (blur + pixel noise; zero work when the scenario has neither), step
(``SimPlant.apply``: the kinematic substeps and the power model) and write (one step's
``LogWriter.add_step`` in the write-behind thread, frame conversion included); the mean
frame encode (``LogWriter.encode_ms_total / frames``: the gray conversion), the mean
controller time (the engine's step without the plant's: tracking, MPC, decision) and the
mean hand-over to the writer thread (the loop's wait on it). ``bench_noise`` times the
pixel-noise step alone at sigma 2 on a 640x480 frame, whatever the scenario says.
"""

from __future__ import annotations

import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from replay.config.scenario import Scenario, load_scenario
from replay.engine.engine import StageTimes
from replay.resources import builtin
from replay.se3 import F64
from replay.types import Applied

SCENARIO = builtin("scenarios", "paper")
FRAMES = 30
WARMUP = 3
RECORD_STEPS = 150
NOISE_SIGMA = 2.0  # [grey levels]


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


def _timed_plant(sc: Scenario) -> Any:
    """A SimPlant that keeps the wall time [ms] of every render and disturbance call."""
    from sim_recorder.world import U8, SimPlant

    class TimedPlant(SimPlant):
        def __init__(self, scenario: Scenario) -> None:
            self.render_ms: list[float] = []
            self.disturb_ms: list[float] = []
            self.apply_ms: list[float] = []
            super().__init__(scenario)

        def apply(self, k: int, v: F64) -> Applied:
            t0 = time.perf_counter()
            out = super().apply(k, v)
            self.apply_ms.append((time.perf_counter() - t0) * 1e3)
            return out

        def render(self, t_wc: F64) -> U8:
            t0 = time.perf_counter()
            img = super().render(t_wc)
            self.render_ms.append((time.perf_counter() - t0) * 1e3)
            return img

        def _disturb(self, bgr: U8, k: int) -> U8:
            t0 = time.perf_counter()
            img = super()._disturb(bgr, k)
            self.disturb_ms.append((time.perf_counter() - t0) * 1e3)
            return img

    return TimedPlant(sc)


def bench_record_fps(steps: int = RECORD_STEPS) -> list[dict[str, Any]]:
    """Rows: frames per second of a whole 640x480 recording, its renderer and stages."""
    from sim_recorder.record import record

    sc = load_scenario(SCENARIO).replace(camera={"width": 640, "height": 480},
                                         run={"steps": steps}, trigger={"policy": "self"})
    plants: list[Any] = []

    def factory(s: Scenario) -> Any:
        plants.append(_timed_plant(s))
        return plants[-1]

    times = StageTimes()
    with tempfile.TemporaryDirectory(prefix="stibvs-bench-") as tmp:
        t0 = time.perf_counter()
        rr = record(sc, Path(tmp) / "bench.mcap", plant_factory=factory, times=times)
        wall = time.perf_counter() - t0
    plant = plants[0]
    frames = max(rr.result.steps, 1)
    res = rr.result
    control_ms = res.vta_ms_total + res.mpc_ms_total + times.decide
    return [
        {"name": "record_fps", "value": rr.result.steps / wall, "unit": "fps"},
        {"name": "record_renderer", "value": 1.0 if rr.renderer == "egl" else 0.0,
         "unit": "egl"},
        {"name": "record_render_ms", "value": statistics.median(plant.render_ms), "unit": "ms"},
        {"name": "record_disturb_ms", "value": statistics.median(plant.disturb_ms),
         "unit": "ms"},
        {"name": "record_step_ms", "value": statistics.median(plant.apply_ms),
         "unit": "ms (SimPlant.apply)"},
        {"name": "record_control_ms", "value": control_ms / frames,
         "unit": "ms (mean: tracking, MPC, decision)"},
        {"name": "record_encode_ms", "value": rr.encode_ms_total / frames,
         "unit": "ms (mono8 conversion)"},
        {"name": "record_write_ms", "value": statistics.median(rr.write_ms),
         "unit": "ms (write-behind thread)"},
        {"name": "record_handover_ms", "value": times.sinks.get("WriterSink", 0.0) / frames,
         "unit": "ms (mean wait on the writer)"},
    ]


def bench_noise() -> list[dict[str, Any]]:
    """Row: median time [ms] of the pixel noise (sigma 2) on one 640x480 BGR frame."""
    from sim_recorder.world import gaussian_noise

    img = np.full((480, 640, 3), 128, dtype=np.uint8)
    times = []
    for k in range(WARMUP + FRAMES):
        t0 = time.perf_counter()
        gaussian_noise(img, NOISE_SIGMA, np.random.default_rng([2016, k, 1]))
        times.append((time.perf_counter() - t0) * 1e3)
    return [{"name": "noise_ms_640x480_sigma2", "value": statistics.median(times[WARMUP:]),
             "unit": "ms"}]


def bench_record() -> list[dict[str, Any]]:
    """The suite ``bench/run.py`` calls: the render benchmarks, the recording, the noise."""
    return bench_render() + bench_render_tiny() + bench_record_fps() + bench_noise()


if __name__ == "__main__":
    for row in bench_record():
        print(f"{row['name']:28s} {row['value']:10.2f} {row['unit']}")
