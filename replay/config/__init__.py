"""The files a user writes, validated: scenarios (the controller, the camera, the run) and
topic maps (how a robot's bag maps onto the stack's inputs); :mod:`replay.config.validate`
is the one validation layer of every such file (budgets and platforms of ``verify`` too)."""

from replay.config.scenario import Scenario, load_scenario, scenario_from_text

__all__ = ["Scenario", "load_scenario", "scenario_from_text"]
