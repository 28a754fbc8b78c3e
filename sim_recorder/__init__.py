"""PyBullet YouBot recorder."""

from sim_recorder.urdf import urdf_text
from sim_recorder.world import SimPlant

__all__ = ["SimPlant", "urdf_text"]
