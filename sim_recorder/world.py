"""The PyBullet plant: a YouBot with an eye-in-hand camera in front of a 4-dot target.

World: a light floor, the robot at its home pose (``sim_recorder.urdf``), the target board
and a few coloured boxes behind it. The camera pose at home is ``T_wc0``; the target is
placed at ``T_wt = T_wc0 @ T_ct_initial`` so the first frame shows s(0), and the desired
camera pose is ``T_wt @ inv(T_ct_desired)`` (``replay.stack.scene``).

Target board (target frame, z = 0 is the dots' front face plane, +z points away from the
camera): a white box whose front face sits 0.5 mm behind z = 0 (so the dots win the depth
test), four flat black discs (r = ``DOT_RADIUS`` = 0.02 m, no side wall) centred exactly
at ``scene.points_t``, grey squares in a band along the border (keypoints for ORB, kept
grey so a dark-blob threshold does not see them) and a light pole to the floor. Every
box is a flat-shaded mesh (:mod:`sim_recorder.meshes`), so a face is one grey level.

Motion (:meth:`SimPlant.apply`) is kinematic and deterministic: per substep of at most
10 ms the camera twist is mapped to the 8 joint rates (3 base + 5 arm) with a weighted
damped-least-squares inverse of the camera-frame Jacobian, rate limits and position
limits, and the joints are reset to ``q + qdot h``. No dynamics are stepped.
"""

from __future__ import annotations

import functools
import importlib.metadata
import math
import pkgutil
import statistics
import tempfile
from pathlib import Path
from types import TracebackType

import cv2
import numpy as np
from numpy.typing import NDArray

from replay.config.scenario import Scenario
from replay.engine.plant import Plant
from replay.se3 import F64, achieved_twist, inv, matrix_from_quat, quat_from_matrix
from replay.stack.model import project
from replay.stack.scene import Scene, build_scene
from replay.types import Applied, JsonDict, Observation, Truth
from sim_recorder import urdf
from sim_recorder.errors import SimError
from sim_recorder.meshes import box_file, disc_obj, write_mesh
from sim_recorder.quiet import c_output_to_debug_log

with c_output_to_debug_log("import pybullet"):  # it prints its build time from C
    import pybullet as p

RENDERERS = ("auto", "egl", "tiny")
# Clipping planes [m]. near = 0.1 (not 0.01): with 0.01 the EGL depth buffer z-fights
# between the dots and the board 0.5 mm behind them at 1.4 m.
NEAR, FAR = 0.1, 10.0
LIGHT_DIR = (-0.4, 0.3, 1.0)  # towards the light, world frame
MU = 0.02  # DLS damping
SUBSTEP = 0.01  # longest integration substep [s]
HOME_GAIN = 0.5  # null-space pull of the arm towards home [1/s]
# Joint-rate weights of the weighted DLS (cost qdot' W qdot): the base is cheaper for
# translation, so the arm keeps its posture on long approaches.
WEIGHTS = np.array([0.5, 0.5, 0.5, 1.0, 1.0, 1.0, 1.0, 1.0])
W_HALF = 1.0 / np.sqrt(WEIGHTS)  # W^(-1/2) of _rates
DAMPING = MU**2 * np.eye(6)  # mu^2 I of _rates
EYE_Q = np.eye(len(WEIGHTS))  # the joints' identity
for _const in (WEIGHTS, W_HALF, DAMPING, EYE_Q):
    _const.flags.writeable = False
# Base locomotion power model P = C0 + C1 |v| + C2 |yaw rate| (ours) [W, W s/m, W s/rad].
BASE_C0, BASE_C1, BASE_C2 = 5.0, 60.0, 15.0
GRAVITY = 9.81  # [m/s^2]

U8 = NDArray[np.uint8]
#: column-major 4x4 matrices of the EGL frame's texture projector (:meth:`SimPlant.render`):
#: the identity view, and a projection sending every point to (u, v, w) = (0.5, 0.5, 1)
_IDENTITY_GL = [1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0]
_TEXTURE_CENTRE_GL = [0.0] * 12 + [0.5, 0.5, 0.0, 1.0]


class SimPlant(Plant):
    """The YouBot in PyBullet (``p.DIRECT``, its own physics client)."""

    name = "sim"

    def __init__(self, scenario: Scenario, renderer: str = "auto",
                 robot_urdf: str | None = None) -> None:
        """``renderer``: "auto" (EGL if it works, else TinyRenderer), "egl" or "tiny";
        ``robot_urdf``: the robot's URDF text (a log's attachment) instead of the packaged
        file. Any failure to build the world is a :class:`SimError`."""
        if renderer not in RENDERERS:
            raise SimError(f"--renderer {renderer!r} is not one of {', '.join(RENDERERS)}")
        self._sc = scenario
        self._urdf_text = robot_urdf if robot_urdf is not None else urdf.URDF_PATH.read_text(
            encoding="utf-8")
        self._tmp = tempfile.TemporaryDirectory(prefix="stibvs-world-")
        self._urdf_path = Path(self._tmp.name) / "robot.urdf"
        self._urdf_path.write_text(self._urdf_text, encoding="utf-8")
        self.scene: Scene = build_scene(scenario)
        cam = scenario.camera
        self._fov = math.degrees(2 * math.atan(cam.height / (2 * cam.focal_px)))  # [deg]
        self._cid = -1
        with c_output_to_debug_log("pybullet connect, eglRenderer load, world, probe"):
            self._start(renderer)
        self._renderer = "egl" if self._plugin >= 0 else "tiny"

    def _start(self, renderer: str) -> None:
        """Connect with the EGL plugin unless ``renderer`` is "tiny"; fall back to
        TinyRenderer when the plugin renders background only (or raise for "egl")."""
        self._connect(renderer != "tiny")
        if renderer == "egl" and self._plugin < 0:
            self.close()
            raise SimError("--renderer egl: the eglRenderer plugin could not be loaded "
                           "(no EGL on this machine); use --renderer tiny or auto")
        if self._plugin >= 0 and not self._probe():
            # Shapes created under the plugin do not reach TinyRenderer even after
            # unloadPlugin (frames come out black): rebuild the world without it.
            self._disconnect()
            if renderer == "egl":
                self.close()
                raise SimError("--renderer egl: the eglRenderer plugin renders background "
                               "only here; use --renderer tiny or auto")
            self._connect(False)
        if self._plugin >= 0:  # the plugin prints once more on its first colour-only frame
            self._camera_image(self._t_wc0, segmentation=False)

    def _connect(self, egl: bool) -> None:
        """A new DIRECT client (the EGL plugin first, if asked), the robot at home, the
        target placed from the home camera pose, and the rest of the world."""
        try:
            self._cid = int(p.connect(p.DIRECT))
        except p.error as err:
            raise SimError(f"PyBullet could not start a physics client: {err}") from err
        self._plugin = _load_egl(self._cid) if egl else -1
        p.configureDebugVisualizer(p.COV_ENABLE_SHADOWS, 0, physicsClientId=self._cid)
        p.setGravity(0.0, 0.0, -GRAVITY, physicsClientId=self._cid)
        try:
            self._robot: int = p.loadURDF(str(self._urdf_path), useFixedBase=True,
                                          physicsClientId=self._cid)
        except p.error as err:
            self.close()
            raise SimError(f"the robot URDF does not load in PyBullet: {err}") from err
        self._setup_joints()
        self._set_q(self._q_home)
        self._t_wc0 = self.t_wc()
        self.t_wt: F64 = self._t_wc0 @ self.scene.t_ct_initial
        self.t_wc_desired: F64 = self.t_wt @ inv(self.scene.t_ct_desired)
        self._board = _build_world(self._cid, self.t_wt, self.scene.points_t,
                                   Path(self._tmp.name))

    # ----------------------------------------------------------------- joints
    def _setup_joints(self) -> None:
        idx: dict[str, int] = {}
        for j in range(p.getNumJoints(self._robot, physicsClientId=self._cid)):
            info = p.getJointInfo(self._robot, j, physicsClientId=self._cid)
            idx[info[1].decode()] = j
        self.joint_names: tuple[str, ...] = urdf.BASE_JOINTS + urdf.ARM_JOINTS
        self._joints = [idx[n] for n in self.joint_names]
        self._cam = idx["camera_joint"]
        lo, hi, vmax = [], [], []
        for j in self._joints:
            info = p.getJointInfo(self._robot, j, physicsClientId=self._cid)
            limited = info[8] < info[9]
            lo.append(info[8] if limited else -np.inf)
            hi.append(info[9] if limited else np.inf)
            vmax.append(info[11])
        self._lo, self._hi, self._vmax = np.array(lo), np.array(hi), np.array(vmax)
        self._q_home = np.array([urdf.HOME[n] for n in self.joint_names])
        self._q = self._q_home.copy()

    def _set_q(self, q: F64) -> None:
        """Reset the 8 joints to ``q`` (zero rates), in one call."""
        p.resetJointStatesMultiDof(self._robot, self._joints, [[float(qj)] for qj in q],
                                   physicsClientId=self._cid)
        self._q = q.copy()

    def t_wc(self) -> F64:
        """The current camera pose in the world (4x4)."""
        position, quaternion = self._camera_link()
        t = np.eye(4)
        t[:3, :3] = matrix_from_quat(quaternion)
        t[:3, 3] = position
        return t

    def _camera_link(self) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """The camera link's world position [m] and quaternion (x, y, z, w), from the
        joints as set."""
        st = p.getLinkState(self._robot, self._cam, computeForwardKinematics=True,
                            physicsClientId=self._cid)
        return st[4], st[5]

    def _jacobian(self) -> F64:
        """6x8 camera-frame Jacobian [m/s, rad/s per joint rate] at the current joints."""
        q = self._q.tolist()
        zero = [0.0] * len(q)
        lin, ang = p.calculateJacobian(self._robot, self._cam, [0.0, 0.0, 0.0], q, zero, zero,
                                       physicsClientId=self._cid)
        r_cw = matrix_from_quat(self._camera_link()[1]).T  # the rotation of t_wc()
        return np.vstack([r_cw @ np.asarray(lin), r_cw @ np.asarray(ang)])

    def _rates(self, v: F64) -> F64:
        """Joint rates [m/s, rad/s] for the camera twist ``v``.

        Weighted DLS in the scaled rates y = W^(1/2) qdot (J_s = J W^(-1/2)):
        y = J_s' (J_s J_s' + mu^2 I)^-1 v, plus the arm's pull to home projected onto the
        exact null space of J_s (so it moves no camera; dropped when the rates saturate).
        Joints at a position limit that would move outwards are dropped and the rates
        re-solved; then all rates are scaled by one factor so none exceeds its limit.
        """
        jac = self._jacobian()
        n = len(self._q)
        free = np.ones(n, dtype=bool)
        qdot = np.zeros(n)
        w_half = W_HALF
        for _ in range(3):
            js = jac * (free * w_half)
            y = js.T @ np.linalg.solve(js @ js.T + DAMPING, v)
            home = HOME_GAIN * (self._q_home - self._q) * free
            home[:3] = 0.0
            y_null = (EYE_Q - np.linalg.pinv(js, rcond=1e-6) @ js) @ (home / w_half)
            qdot = (y + y_null) * w_half * free
            if np.any(np.abs(qdot) > self._vmax):  # saturated: drop the posture term first
                qdot = y * w_half * free
            blocked = ((self._q <= self._lo + 1e-9) & (qdot < 0)) | (
                (self._q >= self._hi - 1e-9) & (qdot > 0))
            if not np.any(blocked & free):
                break
            free &= ~blocked
        ratio = float(np.max(np.abs(qdot) / self._vmax))
        return qdot / ratio if ratio > 1.0 else qdot

    # ---------------------------------------------------------------- the plant
    def observe(self, k: int, need_image: bool) -> Observation:
        """Render the frame at step k (always, the recorder logs every frame) and the truth."""
        t_wc = self.t_wc()
        pts_c = _transform(inv(t_wc) @ self.t_wt, self.scene.points_t)
        depths = pts_c[:, 2].copy()
        truth = Truth(project(pts_c, self._sc.camera.focal_px), depths, t_wc, self.t_wt.copy())
        image = self._disturb(self.render(t_wc), k)
        return Observation(k=k, t_ns=k * round(self._sc.mpc.dt * 1e9), image=image,
                           depths=depths.copy(), truth=truth)

    def apply(self, k: int, v: F64) -> Applied:
        """Move the camera with the twist ``v`` [m/s, rad/s] (camera frame) for dt, through
        the joints, with the scenario's velocity disturbances and base push.

        The commanded twist becomes ``velocity_scale * v + velocity_noise * n``, n ~ N(0, I)
        from ``default_rng([seed, k, 2])``. During ``push_step <= k < push_step +
        push_steps`` the base joint rates get ``push_velocity`` (world vx [m/s], vy [m/s],
        yaw rate [rad/s]) added after the rate limits (an external push).
        """
        v_in = np.asarray(v, dtype=np.float64).reshape(-1)
        if v_in.shape != (6,) or not np.all(np.isfinite(v_in)):
            raise ValueError(f"apply: the twist must be 6 finite numbers, got {v!r}")
        d = self._sc.disturbance
        noise = np.random.default_rng([self._sc.run.seed, k, 2]).standard_normal(6)
        v_eff = d.velocity_scale * v_in + d.velocity_noise * noise
        push = np.zeros(len(self._q))
        if d.push_step >= 0 and d.push_step <= k < d.push_step + d.push_steps:
            push[:3] = d.push_velocity
        dt = self._sc.mpc.dt
        n_sub = max(1, math.ceil(dt / SUBSTEP - 1e-9))
        t0, q0 = self.t_wc(), self._q.copy()
        for _ in range(n_sub):
            qdot = self._rates(v_eff) + push
            self._set_q(np.clip(self._q + qdot * (dt / n_sub), self._lo, self._hi))
        qd_mean = (self._q - q0) / dt
        return Applied(achieved=achieved_twist(t0, self.t_wc(), dt), joint_names=self.joint_names,
                       joint_positions=self._q.copy(), joint_velocities=qd_mean,
                       power_w=self._power(0.5 * (q0 + self._q), qd_mean))

    def realised_twists(self, k: int, inputs: F64) -> F64 | None:
        """The twists the arm realises for ``inputs`` (d, 6) applied from the joints now:
        :meth:`apply`'s substeps through :meth:`_rates` (rate and position limits, the
        DLS near singularities) without its disturbances, the joints restored after."""
        seq = np.asarray(inputs, dtype=np.float64).reshape(-1, 6)
        dt = self._sc.mpc.dt
        n_sub = max(1, math.ceil(dt / SUBSTEP - 1e-9))
        q_now = self._q.copy()
        out = np.empty_like(seq)
        try:
            for j, v in enumerate(seq):
                t0 = self.t_wc()
                for _ in range(n_sub):
                    self._set_q(np.clip(self._q + self._rates(v) * (dt / n_sub), self._lo,
                                        self._hi))
                out[j] = achieved_twist(t0, self.t_wc(), dt)
        finally:
            self._set_q(q_now)
        return out

    @property
    def joint_bounds(self) -> tuple[F64, F64]:
        """The joints' lower and upper position limits [m, rad] (infinite where none)."""
        return self._lo.copy(), self._hi.copy()

    @property
    def home_joints(self) -> F64:
        """The joint positions the plant starts from (home) [m, rad]."""
        return self._q_home.copy()

    def set_joints(self, q: F64) -> None:
        """Put the robot at the joint positions ``q`` [m, rad], clipped to their limits."""
        self._set_q(np.clip(np.asarray(q, dtype=float), self._lo, self._hi))

    def camera_jacobian(self) -> F64:
        """The 6x8 camera-frame Jacobian at the joints as set [m/s, rad/s per joint rate]."""
        return self._jacobian()

    def features_now(self) -> tuple[F64, F64]:
        """The target's points as the camera sees them at the joints as set, without
        rendering: features [px] (2n,) and depths [m] (n,)."""
        pts_c = _transform(inv(self.t_wc()) @ self.t_wt, self.scene.points_t)
        return project(pts_c, self._sc.camera.focal_px), pts_c[:, 2].copy()

    def actuation_map(self, k: int) -> F64 | None:
        """The map ``M`` from a commanded twist to the realised one, :meth:`_rates`
        linearised at the joints now: the weighted DLS through the Jacobian,
        ``M = G (G + mu^2 I)^-1`` with ``G = J_s J_s'`` over the joints free to move (the
        null-space pull moves no camera; rate saturation is the input set's, not M's).
        Its eigenvalues ``sigma^2 / (sigma^2 + mu^2)`` fall to 0 along a singular
        direction, where the arm realises nothing of the command."""
        _, _, g = self._dls_parts()
        return np.asarray(np.linalg.solve((g + DAMPING).T, g.T).T)

    def joint_rate_map(self, k: int) -> F64 | None:
        """The 8x6 joint rates per unit twist of :meth:`_rates`'s weighted DLS at the
        joints now, ``W^(-1/2) J_s' (G + mu^2 I)^-1`` over the joints free to move (the
        null-space pull apart: it is dropped when the rates saturate)."""
        scale, js, g = self._dls_parts()
        return np.asarray(scale[:, None] * np.linalg.solve(g + DAMPING, js).T)

    def _dls_parts(self) -> tuple[F64, F64, F64]:
        """The weighted DLS of :meth:`_rates` linearised at the joints now, over the joints
        free to move: the column scale ``W^(-1/2)`` (0 for a joint at a limit), ``J_s`` and
        ``G = J_s J_s'``."""
        free = (self._q > self._lo + 1e-9) & (self._q < self._hi - 1e-9)
        scale = free * W_HALF
        js = self._jacobian() * scale
        return scale, js, js @ js.T

    def _power(self, q_mid: F64, qdot: F64) -> float:
        """Locomotion power over the step [W].

        Arm: sum_i |tau_i qdot_i| over the 5 arm joints, tau from PyBullet's inverse
        dynamics (URDF masses, gravity, zero acceleration) at the step's mid joint
        positions and mean rates. Base: ``P = C0 + C1 |v| + C2 |yaw rate|`` with
        C0 = 5 W, C1 = 60 W s/m, C2 = 15 W s/rad (ours, a mecanum base at walking pace).
        """
        tau = p.calculateInverseDynamics(self._robot, [float(x) for x in q_mid],
                                         [float(x) for x in qdot], [0.0] * len(qdot),
                                         physicsClientId=self._cid)
        arm = float(np.sum(np.abs(np.asarray(tau)[3:] * qdot[3:])))
        base = BASE_C0 + BASE_C1 * float(np.hypot(qdot[0], qdot[1])) + BASE_C2 * abs(float(qdot[2]))
        return arm + base

    # --------------------------------------------------------------- rendering
    def render(self, t_wc: F64) -> U8:
        """A noise-free BGR frame (H, W, 3) seen from camera pose ``t_wc``."""
        rgba, _ = self._camera_image(t_wc, segmentation=False)
        return np.asarray(cv2.cvtColor(rgba, cv2.COLOR_RGBA2BGR), dtype=np.uint8)

    def reference_image(self) -> U8:
        """The noise-free frame at the desired camera pose (the ORB reference)."""
        return self.render(self.t_wc_desired)

    def _camera_image(self, t_wc: F64, segmentation: bool) -> tuple[U8, NDArray[np.int32]]:
        cam = self._sc.camera
        t_gl = t_wc @ np.diag([1.0, -1.0, -1.0, 1.0])  # OpenGL camera: y up, looking along -z
        view = [float(x) for x in inv(t_gl).T.reshape(-1)]  # column-major
        proj = list(p.computeProjectionMatrixFOV(self._fov, cam.width / cam.height, NEAR, FAR))
        if self._plugin < 0:
            # TinyRenderer samples pixel corners, not centres: its frame comes out shifted
            # by (+0.5, -0.5) px. Shift the NDC by (-0.5, +0.5) px (m8, m9 multiply z_eye,
            # and w_clip = -z_eye) so that truth and image agree in both renderers.
            proj[8] += 1.0 / cam.width
            proj[9] += 1.0 / cam.height
        flags = 0 if segmentation else p.ER_NO_SEGMENTATION_MASK
        mode = p.ER_BULLET_HARDWARE_OPENGL if self._plugin >= 0 else p.ER_TINY_RENDERER
        extra: dict[str, list[float]] = {}
        if self._plugin >= 0:
            # The plugin's default pass renders a 4096x4096 shadow map of the whole scene
            # before every frame whatever shadow=0 and COV_ENABLE_SHADOWS say (3/4 of a
            # frame on llvmpipe, and shadow acne on the board); its projective-texture
            # pass has the same lighting without shadows. The projector maps every
            # vertex to the texture's centre (u, v) = (0.5, 0.5): the plain colour.
            flags |= p.ER_USE_PROJECTIVE_TEXTURE
            extra = {"projectiveTextureView": _IDENTITY_GL,
                     "projectiveTextureProj": _TEXTURE_CENTRE_GL}
        out = p.getCameraImage(cam.width, cam.height, view, proj, shadow=0,
                               lightDirection=list(LIGHT_DIR), renderer=mode, flags=flags,
                               physicsClientId=self._cid, **extra)
        rgba = np.asarray(out[2], dtype=np.uint8).reshape(cam.height, cam.width, 4)
        seg = np.asarray(out[4], dtype=np.int32).reshape(cam.height, cam.width) if segmentation \
            else np.zeros((0, 0), dtype=np.int32)
        return rgba, seg

    def _probe(self) -> bool:
        """True if a frame from home shows the target board (not background only)."""
        rgba, seg = self._camera_image(self._t_wc0, segmentation=True)
        return bool(np.any((seg & ((1 << 24) - 1)) == self._board)) and float(rgba.std()) > 1.0

    def _disturb(self, bgr: U8, k: int) -> U8:
        """Blur (sigma ``blur_px``) then Gaussian pixel noise (``image_sigma``) from
        ``default_rng([seed, k, 1])``, clipped to uint8 (:func:`gaussian_noise`)."""
        nz = self._sc.noise
        img: U8 = bgr
        if nz.blur_px > 0:
            img = np.asarray(cv2.GaussianBlur(img, (0, 0), sigmaX=nz.blur_px), dtype=np.uint8)
        if nz.image_sigma > 0:
            img = gaussian_noise(img, nz.image_sigma,
                                 np.random.default_rng([self._sc.run.seed, k, 1]))
        return img

    # ------------------------------------------------------------------- misc
    @property
    def renderer(self) -> str:
        """The renderer in use: "egl" or "tiny"."""
        return self._renderer

    def info(self) -> JsonDict:
        """Plant facts for the log's metadata."""
        return {
            "plant": self.name,
            "renderer": self._renderer,
            "urdf": "youbot.urdf",
            "robot": urdf.ROBOT_NAME,
            "pybullet": importlib.metadata.version("pybullet"),
            "joint_names": list(self.joint_names),
            "home_q": [float(x) for x in self._q_home],
            "t_wt": self.t_wt.tolist(),
            "t_wc_desired": self.t_wc_desired.tolist(),
        }

    def attachments(self) -> dict[str, bytes]:
        """The URDF the world was built from (a log carries it for ``--plant sim``)."""
        return {"youbot.urdf": self._urdf_text.encode("utf-8")}

    def _disconnect(self) -> None:
        """Disconnect the physics client only (the URDF and mesh files stay for a reconnect)."""
        if self._cid >= 0:
            with c_output_to_debug_log("pybullet disconnect"):  # "Destroy EGL OpenGL window."
                p.disconnect(physicsClientId=self._cid)
            self._cid = -1

    def close(self) -> None:
        """Disconnect the physics client and remove the URDF and mesh files (idempotent)."""
        self._disconnect()
        self._tmp.cleanup()

    def __enter__(self) -> SimPlant:
        return self

    def __exit__(self, *exc: type[BaseException] | BaseException | TracebackType | None) -> None:
        self.close()


#: bits of the uniform that index the noise table of :func:`gaussian_noise`
_NOISE_BITS = 16
_NOISE_REFINE = np.int16(-32768)  # table entry: "the bucket spans several grey levels"


@functools.lru_cache(maxsize=8)
def _noise_table(sigma: float) -> NDArray[np.int16]:
    """Grey-level offset ``rint(sigma * z)`` for each of the 2^16 equal-probability buckets
    of z ~ N(0, 1) (bucket b: the uniform in [b, b + 1) / 2^16); ``_NOISE_REFINE`` where the
    offset is not the same over the whole bucket (the ~2 * 4.2 sigma level boundaries and
    the two tail buckets)."""
    nd = statistics.NormalDist()
    top = math.ceil(10.0 * sigma) + 1  # |offset| <= 10 sigma covers the 2^-69 resolution
    levels = np.arange(-top, top + 1)
    # the uniform at which the offset steps from n to n + 1: Phi((n + 1/2) / sigma)
    cuts = np.array([nd.cdf((n + 0.5) / sigma) for n in levels[:-1]])
    edges = np.arange(2**_NOISE_BITS + 1, dtype=np.float64) / 2**_NOISE_BITS
    at = levels[0] + np.searchsorted(cuts, edges, side="right")  # offset at each edge
    table = np.where(at[:-1] == at[1:], at[:-1], _NOISE_REFINE).astype(np.int16)
    table[0] = table[-1] = _NOISE_REFINE
    return table


def gaussian_noise(img: U8, sigma: float, rng: np.random.Generator) -> U8:
    """``clip(img + rint(sigma * z), 0, 255)``, z ~ N(0, 1) i.i.d. per pixel and channel.

    The same distribution as rounding ``img + sigma * standard_normal(...)`` (which is
    ``img + rint(sigma * z)`` for an integer img), drawn 5x faster by inverse-CDF
    sampling: a 16-bit uniform per value picks an equal-probability bucket of z, a table
    gives its grey-level offset, and the few values whose bucket straddles a level
    boundary or is a tail (~0.03 %) get the exact ``rint(sigma * Phi^-1(u))`` from a
    53-bit refinement of their uniform. Deterministic in ``rng`` (and little-endian-free:
    only ``integers`` and ``random`` are drawn).
    """
    table = _noise_table(float(sigma))
    u = rng.integers(0, 2**_NOISE_BITS, size=img.shape, dtype=np.uint16)
    off = table[u]
    idx = np.flatnonzero(off == _NOISE_REFINE)
    if idx.size:
        flat = off.reshape(-1)
        frac = (u.reshape(-1)[idx] + rng.random(idx.size)) / 2**_NOISE_BITS
        frac = np.clip(frac, 2.0**-80, 1.0 - 2.0**-53)
        nd = statistics.NormalDist()
        z = np.array([nd.inv_cdf(float(x)) for x in frac])
        flat[idx] = np.clip(np.rint(sigma * z), -32767, 32767).astype(np.int16)
    out = np.add(img, off, dtype=np.int16)
    return np.asarray(np.clip(out, 0, 255, out=out), dtype=np.uint8)


def _load_egl(cid: int) -> int:
    """Load the eglRenderer plugin into client ``cid``; -1 if it is not available."""
    loader = pkgutil.get_loader("eglRenderer")
    path = getattr(loader, "get_filename", lambda: None)() if loader is not None else None
    if not path:
        return -1
    try:
        return int(p.loadPlugin(path, "_eglRendererPlugin", physicsClientId=cid))
    except p.error:
        return -1


def _transform(t: F64, pts: F64) -> F64:
    return (t[:3, :3] @ pts.T).T + t[:3, 3]


def _visual(cid: int, kind: str, size: tuple[float, ...], rgba: tuple[float, ...],
            pos: tuple[float, ...] = (0.0, 0.0, 0.0), meshes: Path | None = None) -> int:
    """A visual shape: ("box", half extents), ("disc", (radius,)) in the plane z = 0
    facing -z, or ("cyl", (radius, length)) [m]. Boxes and discs are flat-shaded OBJ
    meshes written into ``meshes`` (:mod:`sim_recorder.meshes`: PyBullet's own box is
    shaded as a cone of grey levels under EGL)."""
    if kind in ("box", "disc"):
        if meshes is None:
            raise SimError(f"a {kind} visual needs the plant's mesh folder")
        if kind == "box":  # the position is in the mesh's vertices
            path, frame = box_file(meshes, size, pos), [0.0, 0.0, 0.0]
        else:
            path, frame = write_mesh(meshes, disc_obj(size[0])), list(pos)
        return int(p.createVisualShape(p.GEOM_MESH, fileName=str(path), rgbaColor=list(rgba),
                                       specularColor=[0.0, 0.0, 0.0], visualFramePosition=frame,
                                       physicsClientId=cid))
    return int(p.createVisualShape(p.GEOM_CYLINDER, radius=size[0], length=size[1],
                                   rgbaColor=list(rgba), specularColor=[0.0, 0.0, 0.0],
                                   visualFramePosition=list(pos), physicsClientId=cid))


def _body(cid: int, shape: int, t: F64) -> int:
    """A static, visual-only body with frame ``t``."""
    return int(p.createMultiBody(0.0, -1, shape, list(t[:3, 3]), list(quat_from_matrix(t[:3, :3])),
                                 physicsClientId=cid))


def _build_world(cid: int, t_wt: F64, points_t: F64, meshes: Path) -> int:
    """Floor, target board (returns its body id), pole and clutter; box meshes go to
    ``meshes``."""
    _body(cid, _visual(cid, "box", (10.0, 10.0, 0.01), (0.82, 0.82, 0.78, 1.0),
                       (0.0, 0.0, -0.01), meshes), np.eye(4))
    board = _build_board(cid, t_wt, points_t, meshes)
    _build_surroundings(cid, t_wt, points_t, meshes)
    return board


#: radius of the four target dots [m]: >= 4 px at the paper start at 320x240
DOT_RADIUS = 0.02

def _board_extent(points_t: F64) -> tuple[float, float, float, float]:
    """Board centre and half sizes (cx, cy, hx, hy) [m]: the points with >= 8.5 cm margin."""
    lo, hi = points_t[:, :2].min(axis=0), points_t[:, :2].max(axis=0)
    c, h = (lo + hi) / 2, np.maximum((hi - lo) / 2 + 0.085, 0.15)
    return float(c[0]), float(c[1]), float(h[0]), float(h[1])


def _build_board(cid: int, t_wt: F64, points_t: F64, meshes: Path) -> int:
    """The white board, four black dots at ``points_t`` and grey squares near the border,
    as one multibody (base = board) at the target frame."""
    cx, cy, hx, hy = _board_extent(points_t)
    board = _visual(cid, "box", (hx, hy, 0.005), (1.0, 1.0, 1.0, 1.0), (cx, cy, 0.0055), meshes)
    shapes = [_visual(cid, "disc", (DOT_RADIUS,), (0.0, 0.0, 0.0, 1.0), meshes=meshes)
              for _ in points_t]
    pos = [(float(x), float(y), 0.0) for x, y, _ in points_t]
    rng = np.random.default_rng(12345)  # a fixed pattern, the same in every run
    for side in range(4):
        for f in np.linspace(-0.85, 0.85, 7):
            half = float(rng.uniform(0.006, 0.012))
            grey = float(rng.uniform(0.62, 0.78))
            inset = float(rng.uniform(0.02, 0.03))
            x = cx + (f * hx if side < 2 else (hx - inset) * (1 if side == 2 else -1))
            y = cy + (f * hy if side >= 2 else (hy - inset) * (1 if side == 0 else -1))
            # bars (2.5:1) of light grey: corners for ORB, never a round dark dot
            ext = (half, 0.4 * half) if side >= 2 else (0.4 * half, half)
            shapes.append(_visual(cid, "box", (*ext, 0.0005), (grey, grey, grey, 1.0),
                                  meshes=meshes))
            pos.append((x, y, 0.0005))
    n = len(shapes)
    quat = list(quat_from_matrix(t_wt[:3, :3]))
    return int(p.createMultiBody(
        0.0, -1, board, list(t_wt[:3, 3]), quat,
        linkMasses=[0.0] * n, linkCollisionShapeIndices=[-1] * n,
        linkVisualShapeIndices=shapes, linkPositions=[list(x) for x in pos],
        linkOrientations=[[0.0, 0.0, 0.0, 1.0]] * n, linkInertialFramePositions=[[0.0] * 3] * n,
        linkInertialFrameOrientations=[[0.0, 0.0, 0.0, 1.0]] * n, linkParentIndices=[0] * n,
        linkJointTypes=[p.JOINT_FIXED] * n, linkJointAxis=[[0.0, 0.0, 1.0]] * n,
        physicsClientId=cid))


def _build_surroundings(cid: int, t_wt: F64, points_t: F64, meshes: Path) -> None:
    """A light pole from the floor to the board's lower edge (behind it) and coloured
    boxes 1-2.5 m behind the target."""
    cx, cy, _, hy = _board_extent(points_t)
    normal = t_wt[:3, 2]  # away from the camera
    bottom = _transform(t_wt, np.array([[cx, cy + hy, 0.02]]))[0] + 0.02 * normal
    height = float(bottom[2]) + 0.03
    t_pole = np.eye(4)
    t_pole[:3, 3] = (bottom[0], bottom[1], height / 2)
    _body(cid, _visual(cid, "cyl", (0.015, height), (0.7, 0.7, 0.7, 1.0)), t_pole)
    fwd = np.array([normal[0], normal[1], 0.0]) / (np.hypot(normal[0], normal[1]) + 1e-12)
    left = np.array([-fwd[1], fwd[0], 0.0])
    clutter = (  # (behind, left, half size, rgba)
        (1.2, -0.9, 0.25, (0.85, 0.35, 0.3, 1.0)),
        (1.8, 0.2, 0.35, (0.35, 0.7, 0.35, 1.0)),
        (1.0, 1.0, 0.2, (0.45, 0.55, 0.9, 1.0)),
        (2.4, -0.3, 0.45, (0.9, 0.8, 0.3, 1.0)),
        (1.5, -1.8, 0.3, (0.65, 0.45, 0.75, 1.0)),
    )
    for behind, side, half, rgba in clutter:
        t_box = np.eye(4)
        t_box[:3, 3] = t_wt[:3, 3] + behind * fwd + side * left
        t_box[2, 3] = half
        _body(cid, _visual(cid, "box", (half, half, half), rgba, meshes=meshes), t_box)
