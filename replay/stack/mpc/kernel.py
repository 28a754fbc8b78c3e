"""The compiled SQP of the condensed OCP: CasADi's generated C of
:class:`replay.stack.mpc.condensed.Condensed`'s functions and ``sqp_kernel.c`` (the SQP and
its dense QP solver), built once with the system C compiler and cached on disk.

The cache key is the SHA-256 of what the C source is made from (the OCP's shape, the
CasADi version, the text of the Python modules that build and generate it and of
``sqp_kernel.c``) and of the compile options, so that a cached library is found without
generating the code (which takes about 0.1 s). The library is ``mpc-<key>.so`` in the cache
of :mod:`replay.stack.native` (where it lives, how it is built, why it computes the same
bits on every IEEE 754 machine). The scenario's numbers are arguments, not part of the
code: one library serves every scenario of the same shape (horizon, points, terminal
mode).

:func:`load_kernel` returns None, with the reason, when there is no compiler (``$CC``,
else ``cc``), the build fails, or ``STIBVS_MPC_COMPILE=0``: the back-ends then take their
CasADi path, whose plans agree with the kernel's to the solver tolerance, not bit for bit.
Libraries of other sources stay in the cache (a few hundred kB each); delete the
directory to clear it.
"""

from __future__ import annotations

import ctypes
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from replay.stack.mpc.condensed import Condensed
from replay.stack.native import digest, load_library
from replay.types import F64

KERNEL_C = Path(__file__).with_name("sqp_kernel.c")
#: the generated functions are one large straight-line function each: -O1 compiles them
#: about five times faster than -O2, and they run within 10 % of -O2's code; the
#: hand-written kernel is small and gets -O3, its fastest level (the same bits at every
#: level: no contraction, no reassociation)
OPT_GENERATED, OPT_KERNEL = "-O1", "-O3"
PROTOTYPES = """#ifndef casadi_real
#define casadi_real double
#endif
#ifndef casadi_int
#define casadi_int long long int
#endif
int condensed_lin(const casadi_real** arg, casadi_real** res, casadi_int* iw, casadi_real* w,
                  int mem);
int condensed_fg(const casadi_real** arg, casadi_real** res, casadi_int* iw, casadi_real* w,
                 int mem);
"""
STATUS = {0: "converged", 1: "iteration limit", 2: "qp infeasible", 3: "qp iteration limit",
          4: "numerical failure"}


@dataclass(frozen=True)
class KernelResult:
    """The last point ``v`` (inputs clipped to (6), the smallest feasible slack), its
    states ``X_1..X_N`` (``(N, 2n)`` [px], (5) rolled from ``s``), the scaled objective
    there, the largest violation of (7)/(9d) (scaled), the status code (0: converged, see
    ``STATUS``), the SQP iterations and the QP (active-set) iterations."""

    v: F64
    states: F64
    objective: float
    violation: float
    code: int
    iterations: int
    qp_iterations: int

    @property
    def status(self) -> str:
        return STATUS.get(self.code, f"status {self.code}")


class Kernel:
    """One loaded library bound to one :class:`Condensed` (its bounds and constants).

    The arguments and results live in arrays allocated once, so a call costs one copy of
    ``s``, ``z`` and the initial inputs and one foreign call; an instance is not meant to
    be shared by threads (nor is an :class:`~replay.stack.mpc.base.Mpc`)."""

    def __init__(self, lib: ctypes.CDLL, cond: Condensed) -> None:
        self.cond = cond
        self._fn = lib.mpc_sqp
        self._fn.restype = ctypes.c_int
        ptr: list[Any] = [ctypes.c_void_p]
        num: list[Any] = [ctypes.c_int, ctypes.c_double, ctypes.c_int]
        self._fn.argtypes = ptr * 9 + num + ptr * 5
        lib.mpc_work_size.restype = ctypes.c_int
        nv, nx = cond.nv, cond.ocp.nx
        self._v0, self._s, self._z = np.zeros(nv), np.zeros(nx), np.zeros(cond.ocp.nz)
        self._out, self._x, self._fv = np.zeros(nv), np.zeros(cond.nx_all), np.zeros(2)
        self._info = np.zeros(2, dtype=np.intc)
        self._work = np.zeros(int(lib.mpc_work_size()) // 8 + 1)
        self._keep = [np.ascontiguousarray(a, dtype=float) for a in
                      (cond.k, cond.lbx, cond.ubx, cond.lbg, cond.ubg, cond.scal)]
        self._ptr = [a.ctypes.data for a in (self._v0, self._s, self._z, *self._keep)]
        self._out_ptr = [a.ctypes.data for a in (self._out, self._x, self._fv, self._info,
                                                 self._work)]
        self._lib = lib  # keeps the library loaded

    def solve(self, u0: F64, s: F64, z: F64, max_iter: int, tol: float,
              rti: bool = False) -> KernelResult:
        """The SQP from the inputs ``u0 (N, 6)`` (``rti``: one full step, no convergence
        test)."""
        self._v0[: self.cond.nu] = u0.reshape(-1)
        self._s[:], self._z[:] = s, z
        code = self._fn(*self._ptr, max_iter, tol, int(rti), *self._out_ptr)
        return KernelResult(self._out.copy(), self._x.reshape(-1, self._s.size).copy(),
                            float(self._fv[0]), float(self._fv[1]), int(code),
                            int(self._info[0]), int(self._info[1]))


def load_kernel(cond: Condensed) -> tuple[Kernel | None, str]:
    """The compiled kernel of ``cond`` (built on first use), or None and the reason."""

    def sources() -> list[tuple[str, str, str]]:
        generated, kernel = kernel_sources(cond)
        return [("generated", generated, OPT_GENERATED), ("kernel", kernel, OPT_KERNEL)]

    lib, note = load_library("mpc", cache_key(cond), sources, "STIBVS_MPC_COMPILE")
    return (Kernel(lib, cond) if lib is not None else None), note


def cache_key(cond: Condensed) -> str:
    """24 hex digits of the SHA-256 of everything the library is made from (module doc)."""
    from replay.stack import model
    from replay.stack.mpc import condensed

    texts = [Path(m.__file__ or "").read_text() for m in (model, condensed)]
    return digest(repr(cond.shape), str(ca.CasadiMeta.version()), OPT_GENERATED, OPT_KERNEL,
                  Path(__file__).read_text(), KERNEL_C.read_text(), *texts)


def kernel_sources(cond: Condensed) -> tuple[str, str]:
    """The two C sources: CasADi's generated functions; the sizes, prototypes and
    ``sqp_kernel.c``."""
    lin, fg = cond.functions()
    gen = ca.CodeGenerator("condensed", {"with_header": False, "casadi_int": "long long int"})
    gen.add(lin)
    gen.add(fg)
    sizes = {"NV": cond.nv, "NU": cond.nu, "NR": cond.nr, "NG": cond.ng, "NX": cond.nx_all,
             "NXP": cond.ocp.nx, "HAS_TERMINAL": int(cond.ocp.terminal != "none")}
    for tag, fn in (("LIN", lin), ("FG", fg)):
        sizes |= {f"{tag}_SZ_ARG": fn.sz_arg(), f"{tag}_SZ_RES": fn.sz_res(),
                  f"{tag}_SZ_IW": fn.sz_iw(), f"{tag}_SZ_W": fn.sz_w()}
    head = "".join(f"#define {k} {v}\n" for k, v in sizes.items())
    return gen.dump(), head + PROTOTYPES + KERNEL_C.read_text()
