"""What the three commands share: one-line errors, a progress bar, JSON output."""

from __future__ import annotations

import contextlib
import json
import math
import os
import sys
import time
from collections.abc import Callable, Iterator, Mapping
from typing import TYPE_CHECKING

from replay.errors import NothingTracked, StibvsError
from replay.registry import RegistryView
from replay.resources import Kind, names

if TYPE_CHECKING:  # rich and numpy load when a bar is drawn, not for --help
    from rich.progress import Progress

    from replay.types import JsonValue, Observation, StepRecord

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


def guarded(prog: str, fn: Callable[[], int]) -> int:
    """Run ``fn``; a :class:`StibvsError` becomes one line on stderr and exit code 2."""
    try:
        return fn()
    except NothingTracked as err:
        print(f"{prog}: tracked nothing: {err}", file=sys.stderr)
        return EXIT_NOTHING_TRACKED
    except StibvsError as err:
        print(f"{prog}: error: {err}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print(f"{prog}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED


class ProgressSink:
    """A progress bar (steps/s, triggers so far) on a terminal; silent otherwise.
    ``total`` None: the length is not known yet (a bag), the bar pulses."""

    def __init__(self, total: int | None, label: str, enabled: bool | None = None) -> None:
        self.enabled = sys.stderr.isatty() if enabled is None else enabled
        self.triggers = 0
        self._t0 = time.perf_counter()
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

            self._progress = Progress(
                TextColumn(label), BarColumn(), MofNCompleteColumn(),
                TextColumn("{task.fields[rate]:.0f} steps/s, {task.fields[trig]} triggers"),
                TimeRemainingColumn(), console=Console(stderr=True), transient=True,
            )
            self._task = self._progress.add_task(label, total=total, rate=0.0, trig=0)
            self._progress.start()

    def add_step(self, rec: StepRecord, obs: Observation) -> None:
        self.triggers += int(rec.triggered)
        if self._progress is not None:
            rate = (rec.k + 1) / max(time.perf_counter() - self._t0, 1e-9)
            self._progress.update(self._task, advance=1, rate=rate, trig=self.triggers)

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


def name_or_file(kind: Kind, what: str) -> str:
    """The help of a flag that takes a built-in file of ``kind`` by name or any file."""
    return f"{what}: a built-in name ({', '.join(names(kind))}) or a TOML file"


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
