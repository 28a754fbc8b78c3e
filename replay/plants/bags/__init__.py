"""Real robot bags (ROS 1 and ROS 2): reading them (:mod:`.reader`), the plant that plays
one (:mod:`.plant`), the goal taken from a frame (:mod:`.goal`), the ground truth and
received input of pose and twist topics (:mod:`.truth`), and what a bag replay is built
from (:mod:`.options`, :mod:`.setup`). :mod:`.export` writes our logs as bags and
:mod:`.synth` draws synthetic test bags. The replay itself is :mod:`replay.runs.bag`."""

from replay.plants.bags.options import BagOptions, GoalOptions
from replay.plants.bags.plant import BagPlant
from replay.plants.bags.setup import BagSetup, setup_bag

__all__ = ["BagOptions", "BagPlant", "BagSetup", "GoalOptions", "setup_bag"]
