"""Controller stack and replay engine of stibvs: the IBVS model, trackers, the MPC, the
trigger policies, the engine of Algorithm 1, the plants and the log format.

The names below are the public API; they are imported on first use, so that
``import replay`` (and every command's ``--help``) does not pay for CasADi and OpenCV.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from replay.config.scenario import Scenario, load_scenario
    from replay.engine.engine import Engine
    from replay.errors import ConfigError, LogError, StibvsError
    from replay.plants.registry import PLANTS, PlantOptions, make_plant
    from replay.runs.log import replay_log
    from replay.runs.record import RecordResult, record_run
    from replay.runs.result import ReplayResult
    from replay.types import Plan, StepRecord

_WHERE = {
    "ConfigError": "replay.errors",
    "Engine": "replay.engine.engine",
    "LogError": "replay.errors",
    "PLANTS": "replay.plants.registry",
    "Plan": "replay.types",
    "PlantOptions": "replay.plants.registry",
    "RecordResult": "replay.runs.record",
    "ReplayResult": "replay.runs.result",
    "Scenario": "replay.config.scenario",
    "StepRecord": "replay.types",
    "StibvsError": "replay.errors",
    "load_scenario": "replay.config.scenario",
    "make_plant": "replay.plants.registry",
    "record_run": "replay.runs.record",
    "replay_log": "replay.runs.log",
}

__all__ = [
    "PLANTS",
    "ConfigError",
    "Engine",
    "LogError",
    "Plan",
    "PlantOptions",
    "RecordResult",
    "ReplayResult",
    "Scenario",
    "StepRecord",
    "StibvsError",
    "load_scenario",
    "make_plant",
    "record_run",
    "replay_log",
]


def __getattr__(name: str) -> object:
    if name not in _WHERE:
        raise AttributeError(f"module 'replay' has no attribute {name!r}")
    value = getattr(importlib.import_module(_WHERE[name]), name)
    globals()[name] = value
    return value
