"""The choice of one CPU or two for a log replay, on injected machine figures."""

from __future__ import annotations

import pytest

from replay.errors import ConfigError
from replay.runs.cpus import FREE_FOR_TWO, Machine, choose_cpus, this_machine


def machine(usable: int = 2, online: int = 2, load: float | None = 0.1,
            can_fork: bool = True) -> Machine:
    return Machine(usable=usable, online=online, load=load, can_fork=can_fork)


def test_a_quiet_two_core_machine_reads_in_a_child() -> None:
    got = choose_cpus("auto", machine(load=0.3))
    assert got.cpus == 2 and got.reader_process
    assert got.reason == "auto: load 0.3 on 2 CPUs"


@pytest.mark.parametrize("load", [0.6, 1.0, 3.5, 16.0])
def test_a_busy_two_core_machine_reads_inline(load: float) -> None:
    got = choose_cpus("auto", machine(load=load))
    assert got.cpus == 1 and not got.reader_process
    assert got.reason == f"auto: busy, load {load:.1f} on 2 CPUs"


def test_the_threshold_is_on_the_free_cpus() -> None:
    at = machine(load=2 - FREE_FOR_TWO)
    below = machine(load=2 - FREE_FOR_TWO + 0.01)
    assert (choose_cpus("auto", at).cpus, choose_cpus("auto", below).cpus) == (2, 1)


def test_one_usable_cpu_reads_inline_whatever_the_load() -> None:
    got = choose_cpus("auto", machine(usable=1, online=8, load=0.0))
    assert (got.cpus, got.reason) == (1, "auto: this process may run on 1 CPU")


def test_the_affinity_bounds_the_free_cpus() -> None:
    """Two usable CPUs of a large, lightly loaded machine: the two are free."""
    assert machine(usable=2, online=64, load=10.0).free == 2.0
    assert choose_cpus("auto", machine(usable=2, online=64, load=10.0)).cpus == 2
    assert choose_cpus("auto", machine(usable=4, online=4, load=3.0)).cpus == 1


def test_no_fork_reads_inline() -> None:
    got = choose_cpus("auto", machine(can_fork=False))
    assert got.cpus == 1 and "cannot fork" in got.reason


def test_an_unknown_load_takes_two() -> None:
    got = choose_cpus("auto", machine(load=None))
    assert (got.cpus, got.reason) == (2, "auto: 2 CPUs, load unknown")


def test_the_flag_forces_either() -> None:
    busy, one = machine(load=8.0), machine(usable=1, online=1, load=0.0)
    assert (choose_cpus("2", busy).cpus, choose_cpus("2", busy).reason) == (2, "--cpus 2")
    assert choose_cpus("2", one).cpus == 2
    assert (choose_cpus("1", machine(load=0.0)).cpus,
            choose_cpus("1", machine(load=0.0)).reason) == (1, "--cpus 1")


def test_two_forced_without_fork_and_unknown_values_are_config_errors() -> None:
    with pytest.raises(ConfigError, match="--cpus 2: this process cannot fork"):
        choose_cpus("2", machine(can_fork=False))
    with pytest.raises(ConfigError, match="--cpus 3: expected one of auto, 1, 2"):
        choose_cpus("3", machine())


def test_this_machine_reports_figures_in_range() -> None:
    m = this_machine()
    assert 1 <= m.usable <= m.online
    assert m.load is None or m.load >= 0.0
