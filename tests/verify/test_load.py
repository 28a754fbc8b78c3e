"""The audit tracking's point order under a large rotation about the optical axis (the
rotation-mild scenario: s(0) is s* turned by 90 degrees): the audit's points must be the
controller's points, in the controller's order, not renumbered by their image layout."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from replay.config.scenario import load_scenario, scaled
from verify.load import follow_order, load_history

ROOT = Path(__file__).resolve().parents[2]
ROTATION = ROOT / "datasets" / "scenarios" / "rotation-mild.toml"


def test_follow_order_permutes_to_the_reference() -> None:
    ref = np.array([0.0, 0.0, 10.0, 0.0, 0.0, 10.0, 10.0, 10.0])
    swapped = ref.reshape(4, 2)[[2, 0, 3, 1]].reshape(-1) + 0.3
    assert np.allclose(follow_order(swapped, ref), ref + 0.3)
    assert np.array_equal(follow_order(swapped, None), swapped)
    lost = swapped.copy()
    lost[0] = np.nan
    assert np.array_equal(follow_order(lost, ref), lost, equal_nan=True)


def test_audit_tracking_keeps_the_order_under_rotation(tmp_path: Path, synthetic: Any) -> None:
    sc = scaled(load_scenario(ROTATION), 320).replace(run={"steps": 8},
                                                       trigger={"policy": "periodic"})
    log = tmp_path / "rotated.mcap"
    synthetic.write(sc, log)
    ld = load_history(log, small_width=80)
    inp = ld.input
    assert ld.audit_source == "tracked" and inp.truth_features is not None
    # the image layout (top pair by v, each pair by u) numbers these points otherwise
    err = np.abs(inp.audit_features - inp.truth_features)
    assert np.all(np.isfinite(err)) and float(err.max()) < 1.0
    assert sorted(ld.small_frames) == list(range(8))
    assert ld.small_frames[0].shape[1] == 80  # every 4th pixel of 320
