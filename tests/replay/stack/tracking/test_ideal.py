"""The ideal tracker: measured features through, out-of-bounds points invalid."""

from __future__ import annotations

import numpy as np
import pytest

from replay.errors import ConfigError
from replay.stack.tracking import BlobTracker, IdealTracker, OrbTracker, make_tracker
from replay.types import Observation

S_STAR = np.array([-61.0, -38.0, 60.0, -38.0, -56.0, 95.0, 62.0, 92.0])
U_B, V_B = (-319.0, 319.0), (-239.0, 239.0)


def test_passes_features_through() -> None:
    r = IdealTracker(U_B, V_B).track(Observation(0, 0, features=S_STAR + 0.3), None)
    assert r.status == "ok" and r.valid == (True,) * 4
    np.testing.assert_allclose(r.features, S_STAR + 0.3)
    assert r.ms >= 0.0 and r.cpu_ms >= 0.0


def test_out_of_bounds_point_is_invalid() -> None:
    f = S_STAR.copy()
    f[2], f[7] = 320.0, -240.0
    r = IdealTracker(U_B, V_B).track(Observation(0, 0, features=f), None)
    assert r.status == "partial"
    assert r.valid == (True, False, True, False)
    assert np.isnan(r.features[2:4]).all() and np.isnan(r.features[6:8]).all()
    np.testing.assert_allclose(r.features[:2], S_STAR[:2])


def test_boundary_inclusive_and_nan_invalid() -> None:
    f = np.array([319.0, 239.0, -319.0, -239.0, np.nan, 0.0, 0.0, 0.0])
    r = IdealTracker(U_B, V_B).track(Observation(0, 0, features=f), None)
    assert r.valid == (True, True, False, True)


def test_no_features_is_lost() -> None:
    r = IdealTracker(U_B, V_B).track(Observation(0, 0), None)
    assert r.status == "lost" and not any(r.valid) and np.isnan(r.features).all()
    assert r.features.shape == (8,)


def test_factory() -> None:
    assert isinstance(make_tracker("ideal", 640, 480, U_B, V_B), IdealTracker)
    assert isinstance(make_tracker("blobs", 640, 480, U_B, V_B), BlobTracker)
    with pytest.raises(ConfigError, match="reference image"):
        make_tracker("orb", 640, 480, U_B, V_B)
    with pytest.raises(ConfigError, match="not installed"):
        make_tracker("sift", 640, 480, U_B, V_B)


def test_factory_orb_with_reference() -> None:
    from replay.plants import synthetic as synth

    ref = synth.render(S_STAR, 16.0)
    tr = make_tracker("orb", 640, 480, U_B, V_B, reference_image=ref, reference_features=S_STAR)
    assert isinstance(tr, OrbTracker) and tr.name == "orb"
