"""Controller stack and replay engine of stibvs: the IBVS model, trackers, the MPC, the
trigger policies, the engine of Algorithm 1, the plants and the log format."""

from replay.config import Scenario, load_scenario
from replay.engine import Engine
from replay.errors import ConfigError, LogError, StibvsError
from replay.run import ReplayResult, replay_log
from replay.types import Plan, StepRecord

__all__ = [
    "ConfigError",
    "Engine",
    "LogError",
    "Plan",
    "ReplayResult",
    "Scenario",
    "StepRecord",
    "StibvsError",
    "load_scenario",
    "replay_log",
]
