"""The C libraries' build (replay/stack/native.py): the vector flag is part of the cache
key, and a library built with it computes the bits of one built without it (the MPC
kernel on the paper closed loop, the blob kernel on rendered frames)."""

from __future__ import annotations

import ctypes
from pathlib import Path

import numpy as np
import pytest

from replay.stack import native
from replay.stack.mpc import FastMpc
from replay.stack.mpc.closed_loop_states import ClosedLoop, closed_loop, paper_scenario
from replay.stack.mpc.condensed import Condensed
from replay.stack.mpc.fast import KERNEL_MAX_ITER, TOL
from replay.stack.mpc.kernel import Kernel, load_kernel
from replay.stack.tracking import BlobTracker, blobs, dots
from replay.stack.tracking.native import KERNEL_C, OPT, BlobKernel
from replay.types import Observation
from tests.replay.stack.tracking.test_blob_kernel import H, W, frames

WIDE = native.wide_flags() != ()
pytestmark = [pytest.mark.needs_compiler,
              pytest.mark.skipif(not WIDE, reason="a CPU without AVX2: nothing to compare")]


def test_the_vector_flag_is_part_of_the_cache_key(monkeypatch: pytest.MonkeyPatch) -> None:
    wide = native.digest("x")
    monkeypatch.setattr(native, "wide_flags", lambda: ())
    assert native.digest("x") != wide
    assert "-mavx2" not in native.cflags()


def _narrow(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    """Build without the vector flag, into an empty cache."""
    monkeypatch.setenv("STIBVS_CACHE_DIR", str(tmp_path))
    monkeypatch.setattr(native, "wide_flags", lambda: ())


def _solves(kernel: Kernel, mpc: FastMpc, cl: ClosedLoop) -> bytes:
    ocp, out = mpc.ocp, []
    for k, s in enumerate(cl.states):
        warm = cl.warm(k)
        u0 = ocp.shifted_inputs(warm, 1) if warm is not None else ocp.zero_inputs
        for rti in (False, True):
            res = kernel.solve(u0, np.asarray(s, float), ocp.depths(None),
                               1 if rti else KERNEL_MAX_ITER, TOL, rti=rti)
            out += [res.v.tobytes(), res.states.tobytes(), np.float64(res.objective).tobytes(),
                    bytes([res.code, res.iterations])]
    return b"".join(out)


def test_the_mpc_kernel_without_avx2_gives_the_same_bits(
        monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    cl = closed_loop(paper_scenario())
    mpc = FastMpc(cl.scenario, cl.z_star)
    assert mpc.kernel is not None
    wide = _solves(mpc.kernel, mpc, cl)
    _narrow(monkeypatch, tmp_path)
    narrow, note = load_kernel(Condensed(mpc.ocp))
    assert narrow is not None and any(tmp_path.glob("mpc-*.so")), note
    assert _solves(narrow, mpc, cl) == wide


def test_the_blob_kernel_without_avx2_gives_the_same_bits(
        monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    def features() -> list[bytes]:
        tracker = BlobTracker(W, H)
        return [tracker.track(Observation(k, 0, image=f), p).features.tobytes()
                for k, (f, p) in enumerate(frames())]

    wide = features()
    _narrow(monkeypatch, tmp_path)
    text = KERNEL_C.read_text()
    lib, _ = native.load_library("blobs", native.digest(OPT, text),
                                 lambda: [("blob_kernel", text, OPT)], "STIBVS_BLOB_COMPILE")
    assert isinstance(lib, ctypes.CDLL) and any(tmp_path.glob("blobs-*.so"))
    kernel = BlobKernel(lib)
    monkeypatch.setattr(blobs, "blob_kernel", lambda: kernel)
    monkeypatch.setattr(dots, "blob_kernel", lambda: kernel)
    assert features() == wide
