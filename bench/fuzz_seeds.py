"""The seed files of ``make fuzz``, made here: one of our MCAP logs (a short PyBullet
recording), ROS 1 bags (plain, LZ4 and BZ2 chunks), a ROS 2 sqlite3 bag and a ROS 2 MCAP
bag (rosbags' writers, :mod:`replay.plants.bags.synth`'s marker frames). Each is small (a few
frames of 320x240 px, tens of kB) so that one replay takes a fraction of a second.

A :class:`Seed` knows the file a mutation goes into (``target``: the bag file, the
``.db3`` or ``.mcap`` of a ROS 2 bag folder, our log), what ``stibvs-replay`` is given
(``path``: the file or the bag folder), the replay's flags, and its frames as stored (the
encoded bytes of each image message, in order: :func:`read_frames`, which reads a mutated
copy the same way, so that a changed frame is seen inside compressed chunks too).
"""

from __future__ import annotations

import shutil
from dataclasses import dataclass
from pathlib import Path

from rosbags.highlevel import AnyReader
from rosbags.rosbag1 import Reader as Reader1
from rosbags.rosbag1 import Writer as Writer1
from rosbags.typesys import Stores, get_typestore

FRAMES = 4  # frames per bag
LOG_STEPS = 6  # steps of the MCAP log
LOG_WIDTH = 160  # of the MCAP log's frames [px]
BAG_CAMERA = "small"  # replay.plants.bags.synth.CAMERAS
#: kind -> (writer kind, frame encoding, ROS 1 chunk compression)
BAGS = {
    "ros1": ("ros1", "jpeg", ""),
    "ros1-lz4": ("ros1", "jpeg", "lz4"),
    "ros1-bz2": ("ros1", "mono8", "bz2"),
    "ros2-sqlite3": ("ros2-sqlite3", "png", ""),
    "ros2-mcap": ("ros2-mcap", "jpeg", ""),
}
KINDS = ("mcap-log", *BAGS)


@dataclass(frozen=True)
class Seed:
    """One seed file (module docstring); ``coding``: the frames' encoding."""

    kind: str
    path: Path
    target: Path
    argv: tuple[str, ...]
    frames: tuple[bytes, ...]
    coding: str

    def placed(self, where: Path) -> tuple[Path, Path]:
        """Copy the seed into the folder ``where``: (the replay's path, the target's)."""
        if self.path == self.target:
            out = where / self.path.name
            return out, out
        dst = where / self.path.name
        shutil.copytree(self.path, dst, dirs_exist_ok=True)
        return dst, dst / self.target.name


def read_frames(path: Path) -> tuple[bytes, ...] | None:
    """The stored bytes of every frame of the bag or log ``path``, in order (rosbags'
    reader for a bag, ours for a log); None where it does not read."""
    try:
        if path.suffix == ".mcap" and path.is_file():
            from replay.log import open_log

            return tuple(bytes(st.image_bytes) for st in open_log(path).iter_steps()
                         if st.image_bytes is not None)
        # the replay's own fallback for a bag without type definitions
        with AnyReader([path], default_typestore=get_typestore(Stores.ROS2_HUMBLE)) as r:
            conns = [c for c in r.connections
                     if c.msgtype.endswith(("/Image", "/CompressedImage"))]
            return tuple(bytes(r.deserialize(raw, c.msgtype).data)
                         for c, _, raw in r.messages(connections=conns))
    except Exception:  # a damaged file: its frames are not those of the seed
        return None


def _recompress(src: Path, dst: Path, fmt: str) -> None:
    """Rewrite the ROS 1 bag ``src`` with ``fmt`` (lz4, bz2) chunks."""
    w = Writer1(dst)
    w.set_compression(Writer1.CompressionFormat[fmt.upper()])
    with Reader1(src) as r:
        w.open()
        try:
            conns = {c.id: w.add_connection(c.topic, c.msgtype, msgdef=c.msgdef.data,
                                            md5sum=c.digest) for c in r.connections}
            for conn, t_ns, raw in r.messages():
                w.write(conns[conn.id], t_ns, raw)
        finally:
            w.close()


def _bag(d: Path, kind: str) -> Seed:
    from replay.plants.bags.synth import write_bag

    writer, encoding, comp = BAGS[kind]
    name = f"{kind}.bag" if writer == "ros1" else kind
    path = d / name
    if comp:
        plain = d / f"{kind}-plain.bag"
        write_bag(plain, writer, BAG_CAMERA, encoding, True, FRAMES)
        _recompress(plain, path, comp)
        plain.unlink()
    else:
        write_bag(path, writer, BAG_CAMERA, encoding, True, FRAMES)
    if writer == "ros1":
        target = path
    else:
        ext = ".db3" if writer == "ros2-sqlite3" else ".mcap"
        target = next(path.glob(f"*{ext}"))
    topic = "/cam/image/compressed" if encoding in ("jpeg", "png") else "/cam/image_raw"
    argv = ("--tracker", "aruco", "--desired-from-frame", "-1", "--image-topic", topic,
            "--policy", "periodic")  # a periodic replay decodes every frame
    return Seed(kind, path, target, argv, read_frames(path) or (), encoding)


def _log(d: Path) -> Seed:
    from replay.config.scenario import load_scenario, scaled
    from replay.resources import resolve
    from sim_recorder.record import record

    path = d / "run.mcap"
    sc = scaled(load_scenario(resolve("scenarios", "paper")), LOG_WIDTH)
    record(sc.replace(run={"steps": LOG_STEPS}), path, image_format="png")
    # the log plant always: another plant would be a new closed-loop run (PyBullet)
    return Seed("mcap-log", path, path, ("--plant", "log"), read_frames(path) or (), "png")


def make_seeds(d: Path, kinds: tuple[str, ...] = KINDS) -> dict[str, Seed]:
    """Write the seeds of ``kinds`` into the folder ``d``."""
    d.mkdir(parents=True, exist_ok=True)
    return {k: _log(d) if k == "mcap-log" else _bag(d, k) for k in kinds}
