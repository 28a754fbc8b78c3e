"""What a real robot's bag says beyond its frames: the input the robot received (the topic
map's twist topic) and ground truth (its pose topic).

*Received input.* The twist topic carries the camera twist ``[T; w]`` [m/s, rad/s] in the
camera frame that the robot received (as ``/cmd/twist`` of our logs; a base ``cmd_vel``
must be transformed to the camera first). Step k's received twist is the latest message
stamped at or before the middle of the step, ``t_k + dt/2`` (the command in force for most
of ``[t_k, t_k+1)`` when the robot's controller publishes once a step, after its own frame),
if it is stamped after ``t_k - dt`` (older: the robot's command stream had stopped; the step
has no received twist). It is written to the replay trace (``/cmd/received``) and the
audits take it as the input that moved the robot.

*Ground truth.* The pose topic carries the camera's pose ``T_wc`` in a world frame
(optical frame: x right, y down, z forward). Step k's pose is the latest stamped at or
before ``t_k`` if at most ``dt/2`` old (the rule of the frames). Two consecutive poses give
the *achieved* twist ``log(T_k^-1 T_k+1) / (t_k+1 - t_k)`` (:func:`replay.se3.se3_log`,
over the poses' own stamps), written as ``/truth/achieved_twist``. With the target's pose
``T_wt`` as well, the step has a full :class:`replay.types.Truth`: the true projection of the
marker's corners into the ideal image of focal lambda (the controller's image, eq. (1)),
their depths and both poses. ``T_wt`` comes from the topic map's ``[target]`` pose, else from
PnP on the goal frame (``T_wt = T_wc(goal) T_cm``, :func:`replay.plants.bags.goal.marker_pose`)
when the goal is a frame and the marker's side is known; a PnP target makes the true
features at the goal frame equal s* up to the PnP fit, so it tells about the motion, not
about the tracker at the goal. Without a target, the poses give the achieved twist only.
Only a single marker of known side (``[marker] ids`` of length 0 or 1, ``size_m > 0``)
has corners to project.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from replay.config.topicmap import Marker, TopicMap
from replay.log.rosmsg import Pose, PoseStamped, Twist, TwistStamped
from replay.se3 import F64, achieved_twist, inv, matrix_from_quat, pose_matrix
from replay.types import Truth

#: ArUco corner order (TL, TR, BR, BL) -> s* order (TL, TR, BL, BR), an involution
#: (:data:`replay.stack.tracking.aruco.CORNER_ORDER`)
_S_ORDER = (0, 1, 3, 2)


def marker_corners(side_m: float) -> F64:
    """The corners TL, TR, BR, BL (4, 3) [m] of a square marker of side ``side_m`` in its
    OpenCV frame (x right, y up, z out of the face; ``SOLVEPNP_IPPE_SQUARE``'s order)."""
    h = side_m / 2.0
    return np.array([[-h, h, 0.0], [h, h, 0.0], [h, -h, 0.0], [-h, -h, 0.0]])


def twist_of(msg: TwistStamped | Twist) -> F64:
    """A ``Twist`` or ``TwistStamped`` as ``[T; w]`` (6,) [m/s, rad/s]."""
    tw = msg.twist if hasattr(msg, "twist") else msg
    lin, ang = tw.linear, tw.angular
    return np.array([lin.x, lin.y, lin.z, ang.x, ang.y, ang.z], dtype=np.float64)


def pose_of(msg: PoseStamped | Pose) -> F64:
    """A ``PoseStamped`` (or ``Pose``) as a 4x4 matrix [m]."""
    pose = msg.pose if hasattr(msg, "pose") else msg
    q, p = pose.orientation, pose.position
    t = np.eye(4)
    t[:3, :3] = matrix_from_quat([q.x, q.y, q.z, q.w])
    t[:3, 3] = (p.x, p.y, p.z)
    return t


def received_at(stamp_ns: int, t_ns: int, dt_ns: int) -> bool:
    """Whether a twist stamped ``stamp_ns`` (the latest at or before ``t_ns + dt/2``) is
    step ``t_ns``'s received input: stamped after ``t_ns - dt`` [ns] (module docstring)."""
    return stamp_ns > t_ns - dt_ns


@dataclass(frozen=True)
class GoalFrame:
    """The goal frame of a bag: its stamp [ns], its index on the image topic and, when the
    marker's side is known, the marker's pose in the camera by PnP (4x4, OpenCV frame)."""

    stamp_ns: int
    index: int
    t_cm: F64 | None = None


@dataclass(frozen=True)
class TruthModel:
    """How a bag's steps get ground truth (module docstring). ``t_wt``: the target's pose in
    the world (None: no target, the achieved twist only); ``corners``: the marker's corners
    in its frame, in s* order (4, 3) [m]; ``lam``: the ideal image's focal [px]."""

    pose_topic: str
    lam: float
    t_wt: F64 | None
    corners: F64 | None
    target_source: str

    def describe(self) -> str:
        """Which truth the figures use, in one phrase (the trace's ``truth_source``)."""
        cam = f"camera poses of {self.pose_topic}"
        if self.t_wt is None:
            return f"{cam} (achieved twist only: {self.target_source})"
        return f"{cam}, target {self.target_source}"

    def truth(self, t_wc: F64) -> Truth | None:
        """The step's truth at camera pose ``t_wc``: the projection of the corners (1) in
        the ideal image [px] and their depths [m], or None without a target."""
        if self.t_wt is None or self.corners is None:
            return None
        t_cm = inv(t_wc) @ self.t_wt
        pc = self.corners @ t_cm[:3, :3].T + t_cm[:3, 3]
        z = pc[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            s = self.lam * pc[:, :2] / z[:, None]
        return Truth(features=s.reshape(-1), depths=z.copy(), t_wc=t_wc.copy(),
                     t_wt=self.t_wt.copy())


def achieved(prev: tuple[int, F64] | None, nxt: tuple[int, F64] | None) -> F64 | None:
    """The achieved camera twist between two stamped poses [m/s, rad/s], None if either is
    missing or they are not in time order."""
    if prev is None or nxt is None or nxt[0] <= prev[0]:
        return None
    return achieved_twist(prev[1], nxt[1], (nxt[0] - prev[0]) / 1e9)


def truth_model(tm: TopicMap, marker: Marker, lam: float, goal: GoalFrame | None,
                goal_pose: F64 | None) -> TruthModel:
    """The truth of a bag with a pose topic: the target from ``[target]``, else by PnP on
    the goal frame (``goal.t_cm``) placed by the camera pose there (``goal_pose``)."""
    single = len(marker.ids) <= 1 and marker.size_m > 0
    corners = marker_corners(marker.size_m)[list(_S_ORDER)] if single else None
    why_not = "" if single else "no single marker of known side ([marker] size_m, one id)"
    t_wt, source = None, why_not or "unknown (no [target] pose and no goal frame by PnP)"
    if tm.target_pose is not None and single:
        t_wt, source = pose_matrix(tm.target_pose), f"pose from [target] of {tm.where}"
    elif single and goal is not None and goal.t_cm is not None:
        if goal_pose is None:
            source = f"unknown (no {tm.pose_topic} pose within dt/2 of the goal frame)"
        else:
            t_wt = goal_pose @ goal.t_cm
            source = (f"by PnP on frame {goal.index} (the {marker.size_m:g} m marker) placed "
                      f"by the camera pose there")
    return TruthModel(tm.pose_topic, lam, t_wt, corners if t_wt is not None else None, source)
