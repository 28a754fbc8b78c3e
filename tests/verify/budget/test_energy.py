"""Compute statistics and the energy model on a known history."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import pytest

from replay.errors import ConfigError
from verify.budget.energy import (
    Platform,
    compute_stats,
    energy,
    load_platform,
    platform_from_dict,
)
from verify.errors import VerifyError

ROOT = Path(__file__).resolve().parents[3]

PLAT = Platform(name="t", busy_w=10.0, idle_w=2.0, cpu_scale=2.0, camera_w=1.0,
                locomotion_scale=1.0)


def test_stats_count_every_call(build: Any) -> None:
    inp = build(steps=12, track_ms=2.0, solve_ms=5.0)  # triggers at 0, 3, 6, 9
    recs = list(inp.records)
    t = recs[3].track
    assert t is not None
    recs[3] = dataclasses.replace(recs[3], track=dataclasses.replace(t, status="lost", ms=4.0))
    st = compute_stats(recs)
    assert st["vta_calls"] == 4 and st["vta_failed"] == 1
    assert st["vta_total_ms"] == pytest.approx(10.0)
    assert st["vta_max_ms"] == 4.0 and st["vta_p50_ms"] == 2.0
    assert st["mpc_solves"] == 4 and st["mpc_total_ms"] == pytest.approx(20.0)
    assert st["compute_total_ms"] == pytest.approx(30.0)


def test_energy_breakdown(build: Any) -> None:
    inp = build(steps=12, track_ms=2.0, solve_ms=5.0, power_w=10.0)
    en = energy(inp.records, PLAT, 0.1)
    t_vta, t_mpc = 2.0 * 8.0 / 1000, 2.0 * 20.0 / 1000  # scaled [s]
    assert en.duration_s == pytest.approx(1.2)
    assert en.breakdown["vta"] == pytest.approx(10.0 * t_vta)
    assert en.breakdown["mpc"] == pytest.approx(10.0 * t_mpc)
    assert en.breakdown["idle"] == pytest.approx(2.0 * (1.2 - t_vta - t_mpc))
    assert en.breakdown["locomotion"] == pytest.approx(10.0 * 12 * 0.1)
    assert en.breakdown["camera"] == pytest.approx(1.2)
    assert en.total_j == pytest.approx(sum(en.breakdown.values()))
    assert en.notes == ()


def test_energy_without_power_notes_it(build: Any) -> None:
    en = energy(build(steps=6, power_w=None).records, PLAT, 0.1)
    assert en.breakdown["locomotion"] == 0.0
    assert any("locomotion" in n for n in en.notes)


def test_platform_files_load() -> None:
    for name in ("arm_board", "laptop"):
        assert load_platform(ROOT / "datasets" / "platforms" / f"{name}.toml").name == name


@pytest.mark.parametrize(("change", "match"), [
    ({"busy_w": "x"}, "'busy_w' must be a number"),
    ({"cpu_scale": 0.0}, r"'cpu_scale' = 0.0 is out of range \(0, 1000\]"),
    ({"extra": 1}, "unknown key 'extra'"),
    ({"format": 2}, "only format 1"),
])
def test_platform_validation(change: dict[str, Any], match: str) -> None:
    d: dict[str, Any] = {"format": 1, "name": "x", "busy_w": 1.0, "idle_w": 1.0,
                         "cpu_scale": 1.0, "camera_w": 0.0, "locomotion_scale": 1.0}
    d.update(change)
    with pytest.raises(VerifyError, match=match):
        platform_from_dict(d, "plat.toml")
    d.pop("extra", None)


def test_platform_missing_key() -> None:
    with pytest.raises(VerifyError, match=r"plat\.toml: missing key 'idle_w'") as err:
        platform_from_dict({"format": 1, "name": "x", "busy_w": 1.0, "cpu_scale": 1.0,
                            "camera_w": 0.0, "locomotion_scale": 1.0}, "plat.toml")
    assert isinstance(err.value.__cause__, ConfigError)  # the one layer's error, wrapped

