"""The files a user writes, validated: scenarios (the controller, the camera, the run) and
topic maps (how a robot's bag maps onto the stack's inputs)."""

from replay.config.scenario import Scenario, load_scenario, scenario_from_text

__all__ = ["Scenario", "load_scenario", "scenario_from_text"]
