"""Shared fixtures: one short real recording (PyBullet + the stack), made once per session;
the ``needs_compiler`` marker: a test of the compiled kernels is skipped, saying why, on a
machine without a C compiler (the rest of the suite runs there on the pure paths)."""

from __future__ import annotations

import os
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from replay.config.scenario import Scenario, load_scenario

ROOT = Path(__file__).resolve().parents[1]


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line("markers", "needs_compiler: the test needs the compiled kernels "
                            "(a C compiler); skipped without one")


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    from replay.stack.native import compiler

    if compiler() is not None:
        return
    skip = pytest.mark.skip(reason=f"no C compiler ({os.environ.get('CC', 'cc')} is not on "
                            "the PATH): the compiled kernels cannot be built")
    for item in items:
        if item.get_closest_marker("needs_compiler") is not None:
            item.add_marker(skip)


def small_scenario(policy: str = "self", steps: int = 30, width: int = 160) -> Scenario:
    from replay.config.scenario import scaled

    sc = scaled(load_scenario(ROOT / "datasets" / "scenarios" / "paper.toml"), width)
    return sc.replace(run={"steps": steps}, trigger={"policy": policy})


@pytest.fixture(scope="session")
def recorded_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from sim_recorder.record import record

    out = tmp_path_factory.mktemp("rec") / "small-self.mcap"
    record(small_scenario(), out)
    return out


@pytest.fixture(scope="session")
def recorded_png_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The same recording with PNG frames (``/camera/image/compressed``)."""
    from sim_recorder.record import record

    out = tmp_path_factory.mktemp("rec") / "small-self-png.mcap"
    record(small_scenario(), out, image_format="png")
    return out


@pytest.fixture
def flipped_after_open(tmp_path: Path) -> Callable[[Path], tuple[Path, Any]]:
    """``make(log)``: a copy of ``log`` opened while intact (its ``LogReader``), then the
    middle byte of the file flipped: a chunk that turns corrupt after the check."""
    from replay.log import open_log

    def make(src: Path) -> tuple[Path, Any]:
        bad = tmp_path / f"flipped-{src.name}"
        shutil.copy(src, bad)
        reader = open_log(bad)
        data = bytearray(bad.read_bytes())
        data[len(data) // 2] ^= 0x01
        bad.write_bytes(bytes(data))
        return bad, reader

    return make
