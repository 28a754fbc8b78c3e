"""The input formats ``stibvs-replay`` reads, and the factory that picks one by the file's
magic or the folder's layout: our MCAP logs (``stibvs``), ROS 2 bags (``ros2``: a bag
folder, a ``.db3`` or a ros2 MCAP of another tool) and ROS 1 bags (``ros1``: ``#ROSBAG``).

An :class:`InputFormat` is registered in :data:`READERS` under its name (third-party
packages: entry point group ``stibvs.readers``); it opens a path as an :class:`Input` when
the path is in its format and returns None otherwise. :func:`open_input` asks each
format in registry order and uses the first that answers. The built-ins are registered
by module path (their code is in :mod:`replay.runs.log` and
:mod:`replay.runs.bag`), so listing them imports neither mcap's reader nor rosbags.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Protocol

from replay.errors import LogError
from replay.registry import Registry

if TYPE_CHECKING:  # the registry itself stays cheap to import (``--help``)
    from replay.engine.engine import Sink
    from replay.runs.result import ReplayRequest, ReplayResult


class Input(Protocol):
    """An opened input: its number of steps (None when unknown before the replay), and
    the replay of it through the engine."""

    @property
    def steps(self) -> int | None: ...

    def cannot_reproduce(self, request: ReplayRequest) -> str | None:
        """Why this replay has no reproduction verdict (one line), None when it has one."""

    def replay(self, request: ReplayRequest, sinks: Sequence[Sink] = ()) -> ReplayResult: ...


class InputFormat(Protocol):
    """Opens ``path`` as an :class:`Input` when it is in this format, else None; a file
    of this format that does not read is a one-line :class:`LogError`."""

    def __call__(self, path: Path) -> Input | None: ...


READERS: Registry[InputFormat] = Registry("reader", "stibvs.readers")
READERS.add("stibvs", "replay.runs.log:open_stibvs",
            "our MCAP logs (ros2 profile, the scenario in the metadata)")
READERS.add("ros2", "replay.runs.bag:open_ros2",
            "ROS 2 bags: a bag folder, a .db3, or a ros2 MCAP of another tool")
READERS.add("ros1", "replay.runs.bag:open_ros1", "ROS 1 bags (#ROSBAG magic, *.bag)")


def open_input(path: str | Path) -> tuple[str, Input]:
    """The name of the first format of :data:`READERS` that opens ``path``, and the opened
    input; a :class:`LogError` naming the file when none does."""
    p = Path(path)
    if not p.exists():
        raise LogError(f"{p}: no such file or folder")
    for name in READERS.names():
        opened = READERS.get(name)(p)
        if opened is not None:
            return name, opened
    raise LogError(f"{p}: not an input stibvs-replay reads ({', '.join(READERS.names())})")
