"""Small C libraries built with the system compiler and cached on disk (the MPC's SQP
kernel, the blob tracker's per-blob arithmetic).

A library lives in ``$STIBVS_CACHE_DIR`` (default ``$XDG_CACHE_HOME/stibvs``, else
``~/.cache/stibvs``) under a name that carries the SHA-256 of everything it is made from,
so a changed source is a new file; it is written to a temporary file and renamed, so
concurrent builds are safe. Floating-point contraction is off (``-ffp-contract=off``, no
fused multiply-add) and nothing reassociates (no ``-ffast-math``): a library computes the
same bits wherever the compiler follows IEEE 754 (x86-64, aarch64). Where the CPU runs
AVX2 (:func:`wide_flags`), the compiler may use its vector instructions: they do the same
IEEE operations on several numbers at once, in the same order (no reassociation, no FMA),
so the bits do not change; the flag is part of the cache key, so a cache shared with a
machine without AVX2 holds one library for each.
"""

from __future__ import annotations

import ctypes
import functools
import hashlib
import os
import platform
import shutil
import subprocess
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path

from replay.cache import cache_dir

CFLAGS = ("-fPIC", "-ffp-contract=off", "-std=c99")


class BuildError(Exception):
    """A C library could not be built (the compiler's first lines in the message)."""


def compiler() -> str | None:
    """The C compiler: ``$CC``, else ``cc``, if it is on the PATH."""
    return shutil.which(os.environ.get("CC", "cc"))


@functools.lru_cache(maxsize=1)
def wide_flags() -> tuple[str, ...]:
    """``("-mavx2",)`` on an x86-64 Linux CPU whose flags (``/proc/cpuinfo``, where the
    kernel lists only what it lets programs use) include avx2, else ``()``. The MPC
    kernel's solve and the blob tracker's local threshold run faster with it (``make
    bench`` times both) and compute the same bits (a test builds both libraries with and
    without the flag and compares them)."""
    if platform.machine() not in ("x86_64", "AMD64") or not sys.platform.startswith("linux"):
        return ()
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return ()
    flags = next((ln.split(":", 1)[1].split() for ln in text.splitlines()
                  if ln.startswith("flags")), [])
    return ("-mavx2",) if "avx2" in flags else ()


def cflags() -> tuple[str, ...]:
    """Every library's flags: ``CFLAGS`` and :func:`wide_flags`."""
    return (*CFLAGS, *wide_flags())


def digest(*parts: str) -> str:
    """24 hex digits of the SHA-256 of ``parts`` and the compile flags (a cache key)."""
    return hashlib.sha256("\0".join((*cflags(), *parts)).encode()).hexdigest()[:24]


def build_shared(cc: str, sources: list[tuple[str, str, str]], path: Path) -> None:
    """Compile ``sources`` ((name, C text, optimisation flag), in parallel) and link them to
    the shared library ``path`` (temporary files, then an atomic rename).

    Raises :class:`BuildError` with the compiler's messages when a step fails."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=path.parent, prefix=".build-") as tmp:
        jobs, objects = [], []
        try:
            for name, text, opt in sources:
                src = Path(tmp) / f"{name}.c"
                src.write_text(text)
                objects.append(str(src.with_suffix(".o")))
                jobs.append(subprocess.Popen([cc, opt, *cflags(), "-c", str(src), "-o",
                                              objects[-1]], stderr=subprocess.PIPE, text=True))
            errors = [job.communicate(timeout=600)[1] for job in jobs]
            lib = Path(tmp) / "library.so"
            if all(job.returncode == 0 for job in jobs):
                out = subprocess.run([cc, "-shared", *objects, "-o", str(lib), "-lm"],
                                     capture_output=True, text=True, timeout=120)
                errors.append(out.stderr)
        except (OSError, subprocess.SubprocessError) as err:
            raise BuildError(f"{cc}: {err}") from err
        if not lib.exists():
            raise BuildError(f"{cc}: {' '.join(errors).strip()[:500]}")
        os.replace(lib, path)


def load_library(name: str, key: str, sources: Callable[[], list[tuple[str, str, str]]],
                 switch: str) -> tuple[ctypes.CDLL | None, str]:
    """The library ``<name>-<key>.so`` from the cache, built from ``sources()`` (the
    arguments of :func:`build_shared`) when missing, and a note saying how: None and why
    with ``<switch>=0``, without a compiler, or when the build or the load fails."""
    if os.environ.get(switch, "1") == "0":
        return None, f"{switch}=0"
    cc = compiler()
    if cc is None:
        return None, "no C compiler (CC or cc)"
    path = cache_dir() / f"{name}-{key}.so"
    try:
        if not path.exists():
            build_shared(cc, sources(), path)
        return ctypes.CDLL(str(path)), f"compiled ({path.name})"
    except (OSError, BuildError) as err:
        return None, f"kernel build failed: {str(err).splitlines()[0] if str(err) else err!r}"
