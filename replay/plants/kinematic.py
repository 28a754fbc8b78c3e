"""The kinematic plant: the target's 3D points seen by a camera that moves exactly by the
commanded twist (true depth, exact rigid motion over dt), with Gaussian tracker noise on
the projected features from a generator keyed by (seed, step), so any step can be
recomputed alone.

The scenario's disturbances apply: the achieved twist is ``velocity_scale * V`` plus
Gaussian ``velocity_noise`` (keyed by (seed, step, 2)), and during the push the camera is
moved by ``push_velocity`` [m/s] in the world frame.
"""

from __future__ import annotations

import numpy as np

from replay.config.scenario import Scenario
from replay.engine.plant import Plant
from replay.se3 import achieved_twist, inv, se3_exp
from replay.stack.model import project
from replay.stack.scene import Scene, build_scene
from replay.types import F64, Applied, JsonDict, Observation, Truth


class KinematicPlant(Plant):
    """Exact rigid camera motion around a static 4-point target (see module docstring)."""

    name = "kinematic"
    has_frames = False

    def __init__(self, sc: Scenario, scene: Scene | None = None) -> None:
        self.sc = sc
        self.scene = scene or build_scene(sc)
        self.t_wt = np.eye(4)
        self.t_wc = self.t_wt @ inv(self.scene.t_ct_initial)
        self.points_w = self.scene.points_t  # target frame = world frame
        self.dt_ns = round(sc.mpc.dt * 1e9)

    def _truth(self) -> Truth:
        pc = (inv(self.t_wc) @ np.column_stack([self.points_w, np.ones(4)]).T).T[:, :3]
        return Truth(project(pc, self.sc.camera.focal_px), pc[:, 2].copy(),
                     self.t_wc.copy(), self.t_wt.copy())

    def observe(self, k: int, need_image: bool) -> Observation:
        truth = self._truth()
        rng = np.random.default_rng([self.sc.run.seed, k])
        sigma = self.sc.noise.feature_sigma_px
        noisy = truth.features + rng.normal(0.0, sigma, truth.features.size)
        return Observation(k=k, t_ns=k * self.dt_ns, features=noisy, depths=truth.depths,
                           truth=truth)

    def apply(self, k: int, v: F64) -> Applied:
        dist = self.sc.disturbance
        rng = np.random.default_rng([self.sc.run.seed, k, 2])
        v_ach = dist.velocity_scale * np.asarray(v, dtype=float)
        if dist.velocity_noise > 0:
            v_ach = v_ach + rng.normal(0.0, dist.velocity_noise, 6)
        before = self.t_wc.copy()
        self.t_wc = self.t_wc @ se3_exp(self.sc.mpc.dt * v_ach)
        if dist.push_step >= 0 and dist.push_step <= k < dist.push_step + dist.push_steps:
            self.t_wc[:3, 3] += self.sc.mpc.dt * np.asarray(dist.push_velocity)
        return Applied(achieved=achieved_twist(before, self.t_wc, self.sc.mpc.dt))

    def realised_twists(self, k: int, inputs: F64) -> F64 | None:
        """A free-flying camera realises every twist it is sent (the disturbances are the
        xi model's)."""
        return np.array(inputs, dtype=np.float64).reshape(-1, 6)

    def info(self) -> JsonDict:
        return {"plant": self.name}
