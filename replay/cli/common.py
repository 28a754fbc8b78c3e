"""What the three commands share: one-line errors, a progress bar, JSON output."""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import sys
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from typing import TYPE_CHECKING, NoReturn

from replay.errors import NothingTracked, StibvsError
from replay.registry import RegistryView

if TYPE_CHECKING:  # rich and numpy load when a bar is drawn, not for --help
    from rich.progress import Progress

    from replay.config.topicmap import TopicFlags
    from replay.types import JsonValue, Observation, StepRecord

REFRESH_S = 0.1  # the progress bar is drawn at most this often [s]
EXIT_OK, EXIT_FAIL, EXIT_BAD_INPUT, EXIT_NOTHING_TRACKED, EXIT_INTERRUPTED = 0, 1, 2, 3, 130


@contextlib.contextmanager
def stdout_to_stderr(enabled: bool = True) -> Iterator[None]:
    """Send file descriptor 1 to stderr while the block runs (C libraries such as
    PyBullet's EGL plugin print to stdout), so ``--json`` output stays one clean object."""
    if not enabled:
        yield
        return
    sys.stdout.flush()
    saved = os.dup(1)
    try:
        os.dup2(2, 1)
        yield
    finally:
        sys.stdout.flush()
        os.dup2(saved, 1)
        os.close(saved)


def check_output_file(path: str | None, flag: str = "-o") -> None:
    """A :class:`StibvsError` naming ``path`` as given when its folder does not exist (the
    file is written through ``PATH.partial`` there, which would fail less clearly)."""
    if not path:
        return
    from pathlib import Path

    folder = Path(path).parent
    if not folder.is_dir():
        what = "is not a folder" if folder.exists() else "does not exist"
        raise StibvsError(f"{flag} {path}: the folder {folder} {what}; create it first or "
                          "pass a path in an existing folder")


class UsageError(Exception):
    """A command line argparse refuses (its message, the usage to print with it)."""

    def __init__(self, message: str, usage: str) -> None:
        super().__init__(message)
        self.usage = usage


class Parser(argparse.ArgumentParser):
    """An argument parser whose errors are raised (:class:`UsageError`), so that a command
    with ``--json`` still prints its one JSON object."""

    def error(self, message: str) -> NoReturn:
        raise UsageError(f"{self.prog}: error: {message}", self.format_usage())


def json_wanted(argv: Sequence[str] | None) -> bool:
    """``--json`` is on the command line (before it is parsed)."""
    return "--json" in (sys.argv[1:] if argv is None else argv)


def command(prog: str, ap: argparse.ArgumentParser, argv: Sequence[str] | None,
            fn: Callable[[argparse.Namespace], int]) -> int:
    """Parse ``argv`` and run ``fn`` (:func:`guarded`); a refused command line is its usage
    and one line on stderr and exit code 2, with ``--json`` also the JSON object of
    :func:`failure`."""
    try:
        args = ap.parse_args(argv)
    except UsageError as err:
        print(err.usage, end="", file=sys.stderr)
        print(err, file=sys.stderr)
        if json_wanted(argv):
            print_json(failure(str(err), EXIT_BAD_INPUT, {}))
        return EXIT_BAD_INPUT
    return guarded(prog, lambda: fn(args), bool(getattr(args, "json", False)))


def failure(error: str, code: int, facts: Mapping[str, object]) -> dict[str, object]:
    """The JSON object of a command that failed: what it knew, the error, the exit code."""
    return {**facts, "error": error, "exit_code": code}


def guarded(prog: str, fn: Callable[[], int], json_out: bool = False) -> int:
    """Run ``fn``; a :class:`StibvsError` becomes one line on stderr and exit code 2 (3
    for :class:`NothingTracked`), and with ``json_out`` also one JSON object on stdout
    with the error, the exit code and what the command had learnt
    (:mod:`replay.facts`). ``fn`` prints its own JSON object when it returns."""
    from replay.facts import collecting

    with collecting() as facts:
        try:
            return fn()
        except NothingTracked as err:
            error, code = f"tracked nothing: {err}", EXIT_NOTHING_TRACKED
            line = error
        except StibvsError as err:
            error, code, line = str(err), EXIT_BAD_INPUT, f"error: {err}"
        except KeyboardInterrupt:
            error, code = "interrupted", EXIT_INTERRUPTED
            line = error
    print(f"{prog}: {line}", file=sys.stderr)
    if json_out:
        print_json(failure(error, code, facts))
    return code


class ProgressSink:
    """A progress bar (steps/s, triggers so far) on a terminal; silent otherwise.
    ``total`` None: the length is not known yet (a bag), the bar pulses."""

    def __init__(self, total: int | None, label: str, enabled: bool | None = None) -> None:
        self.enabled = sys.stderr.isatty() if enabled is None else enabled
        self.triggers = 0
        self._t0 = self._drawn = time.perf_counter()
        self._progress: Progress | None = None
        if self.enabled:
            from rich.console import Console
            from rich.progress import (
                BarColumn,
                MofNCompleteColumn,
                Progress,
                TextColumn,
                TimeRemainingColumn,
            )

            # drawn from add_step, not by a thread: nothing else writes on stderr while a
            # frame decodes (replay.log.image.DecoderMessages takes fd 2 meanwhile)
            self._progress = Progress(
                TextColumn(label), BarColumn(), MofNCompleteColumn(),
                TextColumn("{task.fields[rate]:.0f} steps/s, {task.fields[trig]} triggers"),
                TimeRemainingColumn(), console=Console(stderr=True), transient=True,
                auto_refresh=False,
            )
            self._task = self._progress.add_task(label, total=total, rate=0.0, trig=0)
            self._progress.start()

    def add_step(self, rec: StepRecord, obs: Observation) -> None:
        self.triggers += int(rec.triggered)
        if self._progress is not None:
            now = time.perf_counter()
            rate = (rec.k + 1) / max(now - self._t0, 1e-9)
            draw = now - self._drawn >= REFRESH_S
            self._progress.update(self._task, advance=1, rate=rate, trig=self.triggers,
                                  refresh=draw)
            self._drawn = now if draw else self._drawn

    def close(self) -> None:
        if self._progress is not None:
            self._progress.stop()


def json_clean(x: object) -> JsonValue:
    """``x`` (dicts, lists, tuples, numbers, strings, booleans, None) as JSON data: NaN
    and inf as None (JSON has neither), keys as strings; anything else is a TypeError (as
    ``json.dumps`` would raise)."""
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {str(k): json_clean(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [json_clean(v) for v in x]
    if x is None or isinstance(x, str | int | float):  # bool is an int
        return x
    raise TypeError(f"Object of type {type(x).__name__} is not JSON serializable")


def print_json(obj: Mapping[str, object]) -> None:
    """One JSON object on stdout (NaN and inf become null)."""
    print(json.dumps(json_clean(obj), sort_keys=True))


def one_of(registry: RegistryView) -> str:
    """The registry's names as a flag's help says them: "a, b or c" (loads nothing)."""
    names = registry.names()
    return names[0] if len(names) == 1 else f"{', '.join(names[:-1])} or {names[-1]}"


def catalogue(*registries: RegistryView) -> str:
    """An epilog for ``--help``: every registered name with its description, per kind
    (built-ins are not imported; a plugin shows the package it comes from)."""
    lines: list[str] = []
    for reg in registries:
        lines.append(f"{reg.kind} (entry points: {reg.group}):")
        width = max((len(x.name) for x in reg.listing()), default=0)
        lines += [f"  {x.name:<{width}}  {x.description}" for x in reg.listing()]
    return "\n".join(lines)


def marker_ids(text: str) -> tuple[int, ...]:
    """``--marker-id``: one id, or four comma-separated (``7``, ``1,2,3,4``)."""
    try:
        ids = tuple(int(x) for x in text.split(","))
    except ValueError as err:
        raise argparse.ArgumentTypeError(f"{text!r}: one id or four, comma-separated "
                                         "(7 or 1,2,3,4)") from err
    if len(ids) not in (1, 4) or min(ids) < 0:
        raise argparse.ArgumentTypeError(f"{text!r}: one id or four, comma-separated, >= 0")
    return ids


def add_topic_flags(ap: argparse.ArgumentParser) -> None:
    """The flags of a real robot's bag: the topic map, the topics and the marker."""
    ap.add_argument("--topic-map", help="TOML topic map for real robot bags")
    ap.add_argument("--image-topic", help="image topic of a real bag (overrides the map)")
    ap.add_argument("--camera-info-topic",
                    help="camera info topic of a real bag ('' = none: the scenario's camera)")
    ap.add_argument("--twist-topic", help="a real bag: the camera twist the robot received "
                    "(Twist or TwistStamped)")
    ap.add_argument("--pose-topic", help="a real bag: the camera pose in a world frame "
                    "(PoseStamped), taken as ground truth")
    ap.add_argument("--marker-dict", metavar="DICT", help="the marker's cv2.aruco dictionary "
                    "(DICT_5X5_1000, APRILTAG_36h11, ...; default: searched on the goal frame)")
    ap.add_argument("--marker-id", type=marker_ids, metavar="ID[,ID,ID,ID]",
                    help="one marker (its corners) or four (their centres, in s* order)")
    ap.add_argument("--marker-size", type=float, metavar="M",
                    help="the marker's side [m]: z* by PnP on the goal frame")


def topic_flags(args: argparse.Namespace) -> TopicFlags:
    """The flags of :func:`add_topic_flags` (absent ones None)."""
    from replay.config.topicmap import TopicFlags

    return TopicFlags(**{k: getattr(args, k, None) for k in (
        "topic_map", "image_topic", "camera_info_topic", "twist_topic", "pose_topic",
        "marker_dict", "marker_size")}, marker_ids=getattr(args, "marker_id", None))
