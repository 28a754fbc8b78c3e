"""Test bags made here: a printed ArUco marker seen by a real camera model, written with
rosbags' writers (ROS 1, ROS 2 sqlite3 or mcap storage).

Each frame is drawn exactly through the camera: every pixel's ray (undistorted with the
camera's own model, :meth:`replay.config.camera.CameraModel.normalise`) is intersected with the
marker's board plane at the frame's pose and samples the board texture (``cv2.remap``,
bilinear). The camera moves from an initial pose to the goal along a smooth path
(smoothstep in time, the rotation along its geodesic) and then rests at the goal for a
few frames, like a robot that stopped. The true corners of each frame are
``CameraModel.project`` of the corners at its pose (:func:`true_corners`).

``python -m replay.plants.bags.synth OUT [--kind ros2-mcap] [--camera plumb_bob]
[--encoding jpeg] [--no-camera-info] [--frames 30] [--layout one|four] [--truth]
[--twist-scale 1.0]`` writes one (the bag ``datasets/logs/aruco-ros2`` is
``python -m replay.plants.bags.synth datasets/logs/aruco-ros2 --camera plumb_bob --encoding jpeg
--frames 30``).

With ``truth`` (``--truth``) the bag also carries what a real robot's would: the camera's
pose in the world (the board's frame: x right, y down as printed, z into the board) on
``/cam/pose`` (``PoseStamped``) and the camera twist it received on ``/cam/twist``
(``TwistStamped``, camera frame), both stamped like the frame: the true body twist of the
path from frame i to frame i+1 (:func:`replay.se3.achieved_twist`, zero on the last frame),
times ``twist_scale`` (``--twist-scale 0.8`` plants an actuation error: the robot received
0.8 of the motion it made). The topic map of the bag is written beside it
(``OUT.topics.toml``, with the marker and, for ``layout="one"``, its ``[target]`` pose, see
:mod:`replay.config.topicmap`).
"""

from __future__ import annotations

import argparse
import itertools
import shutil
import sys
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray

from replay.config.camera import CameraModel
from replay.config.topicmap import Marker, TopicMap
from replay.plants.bags.export import open_writer
from replay.se3 import F64, achieved_twist, inv, pose_matrix, se3_exp, se3_log

CAMERAS = {
    "plumb_bob": CameraModel(1280, 720, (910.0, 0.0, 643.1, 0.0, 905.0, 357.4, 0.0, 0.0, 1.0),
                             "plumb_bob", (-0.12, 0.05, 4e-4, -3e-4, 0.0), "synthetic"),
    "fisheye": CameraModel(848, 800, (430.0, 0.0, 425.2, 0.0, 431.0, 398.7, 0.0, 0.0, 1.0),
                           "equidistant", (-0.01, 0.04, -0.03, 0.006), "synthetic"),
    "pinhole": CameraModel(640, 480, (600.0, 0.0, 319.5, 0.0, 600.0, 239.5, 0.0, 0.0, 1.0),
                           "none", (), "synthetic"),
    "small": CameraModel(320, 240, (300.0, 0.0, 159.5, 0.0, 300.0, 119.5, 0.0, 0.0, 1.0),
                         "plumb_bob", (-0.05, 0.01, 0.0, 0.0, 0.0), "synthetic"),
}
DICTIONARY, MARKER_ID, SIDE_M = "DICT_4X4_50", 7, 0.1
MARKER_PX, MARGIN_PX = 60, 15  # texture: the marker (10 px a cell) and its white quiet zone [px]
FOUR_IDS = (1, 2, 3, 4)  # the four-marker board, in s* order TL, TR, BL, BR
FOUR_CENTRE_M = SIDE_M * (MARKER_PX / 2 + MARGIN_PX) / MARKER_PX  # |x|, |y| of a centre [m]
GOAL = (0.01, -0.005, 0.45, 0.05, -0.04, 0.02)  # board in camera at the goal [m, rad]
START = (-0.06, 0.04, 0.75, -0.25, 0.2, 0.35)  # board in camera at the start [m, rad]
DT_NS = 100_000_000  # 10 Hz
REST = 6  # frames at the goal at the end
T_POSE, T_TWIST, T_INFO = "/cam/pose", "/cam/twist", "/cam/camera_info"
#: the marker's OpenCV frame (y up, z out of its face) in the world (the board's frame, y down)
TARGET_POSE = (0.0, 0.0, 0.0, float(np.pi), 0.0, 0.0)


@dataclass(frozen=True)
class Board:
    """The marker's board texture and its side [m]."""

    texture: NDArray[np.uint8]
    side_m: float


def marker_px(dictionary: str) -> int:
    """The side of a marker of ``dictionary`` in the texture [px]: 10 px a cell, border
    included (``MARKER_PX`` for the 4x4 dictionaries)."""
    d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, dictionary))
    return 10 * (int(d.markerSize) + 2)


def _cell(marker_id: int, dictionary: str = DICTIONARY) -> NDArray[np.uint8]:
    """One marker of the dictionary with its white quiet zone."""
    d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, dictionary))
    m = cv2.aruco.generateImageMarker(d, marker_id, marker_px(dictionary))
    return np.asarray(cv2.copyMakeBorder(m, MARGIN_PX, MARGIN_PX, MARGIN_PX, MARGIN_PX,
                                         cv2.BORDER_CONSTANT, value=235), dtype=np.uint8)


def board(layout: str = "one", dictionary: str = DICTIONARY,
          marker_id: int = MARKER_ID) -> Board:
    """The board: marker ``marker_id`` of ``dictionary`` (``layout="one"``), or markers
    ``FOUR_IDS`` of ``DICTIONARY`` on a 2 x 2 grid in s* order TL, TR, BL, BR (``"four"``;
    centres at ``+-FOUR_CENTRE_M``). The marker's side is ``SIDE_M``."""
    if layout == "four":
        c = [_cell(i) for i in FOUR_IDS]
        tex = np.vstack([np.hstack(c[:2]), np.hstack(c[2:])])
        dictionary = DICTIONARY
    else:
        tex = _cell(marker_id, dictionary)
    return Board(np.asarray(tex, dtype=np.uint8),
                 SIDE_M * tex.shape[0] / marker_px(dictionary))


def poses(frames: int) -> list[F64]:
    """Board-in-camera poses (4, 4): ``frames - REST`` moving, then ``REST`` at the goal."""
    t0, t1 = pose_matrix(START), pose_matrix(GOAL)
    xi = se3_log(np.linalg.inv(t0) @ t1)
    n = max(frames - REST, 2)
    out = []
    for i in range(frames):
        a = min(i / (n - 1), 1.0)
        out.append(t0 @ se3_exp(xi * (3 * a**2 - 2 * a**3)))
    return out


def camera_twists(path: list[F64], scale: float = 1.0) -> list[F64]:
    """The body twist [m/s, rad/s] from each camera pose ``T_wc`` to the next over one
    frame, times ``scale``; zero after the last."""
    dt = DT_NS / 1e9
    out = [scale * achieved_twist(a, b, dt) for a, b in itertools.pairwise(path)]
    return [*out, np.zeros(6)]


def true_corners(cam: CameraModel, t_ct: F64) -> F64:
    """The marker's corners TL, TR, BR, BL (4, 2) [px] in the camera's image."""
    h = SIDE_M / 2
    p = np.array([[-h, -h, 0.0], [h, -h, 0.0], [h, h, 0.0], [-h, h, 0.0]])  # y down
    pc = (t_ct[:3, :3] @ p.T).T + t_ct[:3, 3]
    return cam.project(pc[:, :2] / pc[:, 2:3])


def true_centres(cam: CameraModel, t_ct: F64) -> F64:
    """The four-marker board's centres in s* order TL, TR, BL, BR (4, 2) [px] in the
    camera's image."""
    c = FOUR_CENTRE_M
    p = np.array([[-c, -c, 0.0], [c, -c, 0.0], [-c, c, 0.0], [c, c, 0.0]])  # y down
    pc = (t_ct[:3, :3] @ p.T).T + t_ct[:3, 3]
    return cam.project(pc[:, :2] / pc[:, 2:3])


class Renderer:
    """Draws the board at a pose through one camera (the rays are computed once)."""

    def __init__(self, cam: CameraModel, b: Board) -> None:
        self.cam, self.board = cam, b
        u, v = np.meshgrid(np.arange(cam.width, dtype=float), np.arange(cam.height, dtype=float))
        xn = cam.normalise(np.column_stack([u.ravel(), v.ravel()]))
        shape = (cam.height, cam.width)
        self.x = xn[:, 0].reshape(shape).astype(np.float32)
        self.y = xn[:, 1].reshape(shape).astype(np.float32)

    def draw(self, t_ct: F64) -> NDArray[np.uint8]:
        """The frame at board-in-camera pose ``t_ct``: a ray (x, y, 1) meets the board at
        (X, Y) with (X, Y, 1) ~ G (x, y, 1), G = [r1 r2 t]^-1 (the plane's homography)."""
        g = np.linalg.inv(np.column_stack([t_ct[:3, 0], t_ct[:3, 1], t_ct[:3, 3]]))
        g = g.astype(np.float32)
        w = g[2, 0] * self.x + g[2, 1] * self.y + g[2, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            bx = (g[0, 0] * self.x + g[0, 1] * self.y + g[0, 2]) / w
            by = (g[1, 0] * self.x + g[1, 1] * self.y + g[1, 2]) / w
        size = self.board.texture.shape[0]
        scale = np.float32(size / self.board.side_m)
        col = bx * scale + np.float32(size / 2 - 0.5)  # x right, y down as printed
        row = by * scale + np.float32(size / 2 - 0.5)
        bad = ~(w > 0)
        col[bad], row[bad] = -10.0, -10.0
        img = cv2.remap(self.board.texture, col, row, cv2.INTER_LINEAR,
                        borderMode=cv2.BORDER_CONSTANT, borderValue=90)
        return np.asarray(img, dtype=np.uint8)


def corrupted(jpeg: bytes) -> bytes:
    """``jpeg`` with a marker (``FF 12``) written into the middle of its entropy-coded data:
    libjpeg still decodes it into a picture and warns "Corrupt JPEG data: premature end of
    data segment"."""
    b = bytearray(jpeg)
    mid = len(b) // 2
    b[mid:mid + 2] = b"\xff\x12"
    return bytes(b)


def write_bag(out: str | Path, kind: str = "ros2-mcap", camera: str = "plumb_bob",
              encoding: str = "jpeg", camera_info: bool = True, frames: int = 30,
              layout: str = "one", truth: bool = False, twist_scale: float = 1.0,
              dictionary: str = DICTIONARY, marker_id: int = MARKER_ID,
              corrupt: tuple[int, ...] = ()) -> Path:
    """Write the bag (see the module docstring); returns its path. ``encoding``: ``jpeg``
    or ``png`` (CompressedImage on ``/cam/image/compressed``), ``mono8`` or ``bgr8``
    (Image on ``/cam/image_raw``); ``layout``, ``dictionary``, ``marker_id``: the
    :func:`board`; ``corrupt``: the frames whose JPEG data is corrupted (:func:`corrupted`).
    """
    path = Path(out)
    cam = CAMERAS[camera]
    rend = Renderer(cam, board(layout, dictionary, marker_id))
    w, msgs = open_writer(path, kind)
    compressed = encoding in ("jpeg", "png")
    topic = "/cam/image/compressed" if compressed else "/cam/image_raw"
    typ = "sensor_msgs/msg/CompressedImage" if compressed else "sensor_msgs/msg/Image"
    path_ct = poses(frames)
    t_wc = [inv(t) for t in path_ct]
    twists = camera_twists(t_wc, twist_scale)
    try:
        c_img = w.add_connection(topic, typ, typestore=msgs.ts)
        c_info = w.add_connection(T_INFO, "sensor_msgs/msg/CameraInfo",
                                  typestore=msgs.ts) if camera_info else None
        c_pose = w.add_connection(T_POSE, "geometry_msgs/msg/PoseStamped",
                                  typestore=msgs.ts) if truth else None
        c_twist = w.add_connection(T_TWIST, "geometry_msgs/msg/TwistStamped",
                                   typestore=msgs.ts) if truth else None
        for i, t_ct in enumerate(path_ct):
            t_ns = 1_700_000_000_000_000_000 + i * DT_NS
            gray = rend.draw(t_ct)
            if compressed:
                ext = ".jpg" if encoding == "jpeg" else ".png"
                par = [cv2.IMWRITE_JPEG_QUALITY, 92] if encoding == "jpeg" else []
                data = cv2.imencode(ext, gray, par)[1].tobytes()
                data = corrupted(data) if i in corrupt else data
                msg = msgs.compressed(data, encoding, t_ns)
            else:
                img = gray if encoding == "mono8" else cv2.cvtColor(gray, cv2.COLOR_GRAY2BGR)
                msg = msgs.image(np.asarray(img, dtype=np.uint8), t_ns)
            w.write(c_img, t_ns, msgs.serialize(msg))
            if c_info is not None:
                w.write(c_info, t_ns, msgs.serialize(msgs.camera_info(cam, t_ns)))
            if c_pose is not None and c_twist is not None:
                w.write(c_pose, t_ns, msgs.serialize(msgs.pose(t_wc[i], t_ns)))
                w.write(c_twist, t_ns, msgs.serialize(msgs.twist(twists[i], t_ns)))
    finally:
        w.close()
    if truth:
        tm = TopicMap(image_topic=topic, camera_info_topic=T_INFO if camera_info else "",
                      twist_topic=T_TWIST, pose_topic=T_POSE, dt=DT_NS / 1e9,
                      marker=Marker(DICTIONARY if layout == "four" else dictionary,
                                    (marker_id,) if layout == "one" else FOUR_IDS,
                                    SIDE_M),
                      target_pose=TARGET_POSE if layout == "one" else None)
        Path(f"{path}.topics.toml").write_text(tm.to_toml(), encoding="utf-8")
    return path


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m replay.plants.bags.synth", description=__doc__)
    ap.add_argument("out")
    ap.add_argument("--kind", choices=("ros1", "ros2-sqlite3", "ros2-mcap"), default="ros2-mcap")
    ap.add_argument("--camera", choices=tuple(CAMERAS), default="plumb_bob")
    ap.add_argument("--encoding", choices=("jpeg", "png", "mono8", "bgr8"), default="jpeg")
    ap.add_argument("--no-camera-info", action="store_true")
    ap.add_argument("--frames", type=int, default=30)
    ap.add_argument("--truth", action="store_true",
                    help="also write the camera pose (/cam/pose) and received twist (/cam/twist)")
    ap.add_argument("--twist-scale", type=float, default=1.0,
                    help="the received twist is this times the true one (an actuation error)")
    ap.add_argument("--layout", choices=("one", "four"), default="one",
                    help="one marker (its corners) or four (their centres)")
    ap.add_argument("--dictionary", default=DICTIONARY, help="the marker's cv2.aruco dictionary")
    ap.add_argument("--marker-id", type=int, default=MARKER_ID)
    ap.add_argument("--force", action="store_true")
    args = ap.parse_args(argv)
    out = Path(args.out)
    if out.exists():
        if not args.force:
            print(f"{out}: exists (use --force)", file=sys.stderr)
            return 2
        shutil.rmtree(out) if out.is_dir() else out.unlink()
    write_bag(out, args.kind, args.camera, args.encoding, not args.no_camera_info, args.frames,
              args.layout, args.truth, args.twist_scale, args.dictionary, args.marker_id)
    print(out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
