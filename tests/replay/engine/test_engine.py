"""The engine's handling of plants that cannot serve the configuration."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from replay.config.scenario import load_scenario
from replay.engine.build import build_engine
from replay.errors import ConfigError
from replay.plants.kinematic import KinematicPlant
from replay.types import Observation

PAPER = Path(__file__).resolve().parents[3] / "datasets" / "scenarios" / "paper.toml"


class _NoDepth(KinematicPlant):
    """Features but no depths, like a real robot's bag."""

    name = "nodepth"

    def observe(self, k: int, need_image: bool) -> Observation:
        o = super().observe(k, need_image)
        return Observation(k=o.k, t_ns=o.t_ns, features=o.features, truth=o.truth)


def test_known_depth_without_depths_is_a_config_error() -> None:
    sc = load_scenario(PAPER).replace(mpc={"depth": "known"}, run={"tracker": "ideal"})
    with pytest.raises(ConfigError, match="needs measured depths"):
        build_engine(sc).run(_NoDepth(sc), 3)


def test_known_depth_runs_with_depths() -> None:
    sc = load_scenario(PAPER).replace(mpc={"depth": "known"}, run={"tracker": "ideal",
                                                                    "steps": 5})
    res = build_engine(sc).run(KinematicPlant(sc), 5)
    assert res.steps == 5 and res.mpc_solves >= 1 and np.isfinite(res.final_error_px_truth)
    assert np.isfinite(res.final_error_px_tracked)


def test_a_forced_d1_claims_no_certificate() -> None:
    """A trigger with lost points (filled from the prediction) or a failed plan keeps no
    certificate: its tube's beta_0 = eps_trk would not bound the filled points' error."""
    from replay.engine.engine import force_d1
    from replay.types import Certificate, Decision

    cert = Certificate(phase="hold", bound="eps_hold", error_px=0.1, eps_trk=0.6,
                       beta=(0.6, 0.61), cf=(1.0,), xi=(0.01,))
    dec = force_d1(Decision(d=40, policy="certified", certified=True, hold=True,
                            certificate=cert))
    assert (dec.d, dec.certified, dec.hold, dec.certificate) == (1, False, False, None)


def test_record_run_writes_mono8_frames_by_default(tmp_path: Path) -> None:
    """The engine's recording function writes what ``stibvs-record`` writes by default
    (``make demo`` and the workflows call it directly)."""
    from replay.log.reader import open_log
    from replay.plants.registry import make_plant
    from replay.runs.record import record_run
    from tests.conftest import small_scenario

    sc = small_scenario(steps=3)
    out = tmp_path / "r.mcap"
    record_run(sc, out, make_plant("synthetic", sc))
    formats = {st.image_format for st in open_log(out).iter_steps()}
    assert formats == {"mono8"}
