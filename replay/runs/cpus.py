"""One CPU or two for a replay of one of our logs.

On two CPUs the log is read, and its recorded trigger frames are tracked, by a child
process (:mod:`replay.log.reader_process`, :mod:`replay.engine.track_ahead`) while the
engine solves. That pays only where the second CPU is free (``make bench`` measures the
ratio on a quiet machine as ``replay_speedup_2core``); with other jobs running the child
competes with them and the engine waits on it, so it is slower than one CPU. The engine
keeps one CPU busy and the child about half of another, hence the rule of ``auto``
(:func:`choose_cpus`): two CPUs when this process may run on two or more, can fork, and
the machine has at least ``FREE_FOR_TWO`` CPUs free (its CPUs minus the 1-minute load
average); one CPU otherwise. ``--cpus 1`` and ``--cpus 2`` force either. The replay says
which it used, and why (``cpus`` and ``cpus_reason`` in its summary).
"""

from __future__ import annotations

import os
from dataclasses import dataclass

from replay.errors import ConfigError
from replay.log.reader_process import can_fork

#: what ``--cpus`` accepts
CHOICES = ("auto", "1", "2")
#: free CPUs [CPUs] the two-CPU replay needs: one for the engine, half of one for the child
FREE_FOR_TWO = 1.5


@dataclass(frozen=True)
class Machine:
    """What the choice looks at: the CPUs this process may run on
    (``sched_getaffinity``), the machine's CPUs (``os.cpu_count``), its 1-minute load
    average [runnable processes] (None where the platform has none) and whether this
    process may fork a reader child."""

    usable: int
    online: int
    load: float | None
    can_fork: bool

    @property
    def free(self) -> float | None:
        """CPUs [CPUs] neither busy (by the load average) nor out of this process's
        affinity; None when the load is unknown."""
        if self.load is None:
            return None
        return max(0.0, min(float(self.usable), self.online - self.load))


def this_machine() -> Machine:
    """The figures of this process and machine, now."""
    usable = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (
        os.cpu_count() or 1)
    try:
        load: float | None = os.getloadavg()[0]
    except (AttributeError, OSError):  # no load average on this platform
        load = None
    return Machine(usable, os.cpu_count() or usable, load, can_fork())


@dataclass(frozen=True)
class CpuChoice:
    """How many CPUs a replay uses (1: inline; 2: a reader child) and why (one phrase)."""

    cpus: int
    reason: str

    @property
    def reader_process(self) -> bool:
        """True when the log is read by a child process."""
        return self.cpus == 2

    def describe(self) -> str:
        """``2 CPUs (auto: ...)`` as the replay's summary shows it."""
        return f"{self.cpus} CPU{'s' if self.cpus > 1 else ''} ({self.reason})"


def choose_cpus(requested: str, machine: Machine) -> CpuChoice:
    """The CPUs of a log replay: ``requested`` ``1`` or ``2`` as asked, ``auto`` by the
    rule of the module docstring on ``machine``."""
    if requested not in CHOICES:
        raise ConfigError(f"--cpus {requested}: expected one of {', '.join(CHOICES)}")
    if requested == "1":
        return CpuChoice(1, "--cpus 1")
    if requested == "2":
        if not machine.can_fork:
            raise ConfigError("--cpus 2: this process cannot fork a reader process "
                              "(no fork on this platform, or a daemonic worker)")
        return CpuChoice(2, "--cpus 2")
    if machine.usable < 2:
        return CpuChoice(1, f"auto: this process may run on {machine.usable} CPU")
    if not machine.can_fork:
        return CpuChoice(1, "auto: this process cannot fork a reader process")
    free = machine.free
    if free is None:
        return CpuChoice(2, f"auto: {machine.usable} CPUs, load unknown")
    figures = f"load {machine.load:.1f} on {machine.online} CPUs"
    if free < FREE_FOR_TWO:
        return CpuChoice(1, f"auto: busy, {figures}")
    return CpuChoice(2, f"auto: {figures}")
