"""Keep what C libraries print out of our output: PyBullet prints its build time on import
and an EGL/OpenGL banner (``GL_VENDOR=...``, ``ven = Mesa/X.org``, ``Destroy EGL OpenGL
window.``) from C when the eglRenderer plugin loads and unloads, straight to file
descriptors 1 and 2, around Python's ``sys.stdout``.

:func:`c_output_to_debug_log` points both descriptors at a temporary file while its block
runs, then appends what was printed to the debug log (``$STIBVS_DEBUG_LOG``, default
``stibvs-debug.log`` in the system's temporary folder) and to the ``sim_recorder.c``
logger at DEBUG level.
"""

from __future__ import annotations

import contextlib
import functools
import logging
import os
import sys
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

LOG = logging.getLogger("sim_recorder.c")


def debug_log_path() -> Path:
    """Where C output is kept: ``$STIBVS_DEBUG_LOG`` or ``<tmp>/stibvs-debug.log``."""
    env = os.environ.get("STIBVS_DEBUG_LOG")
    return Path(env) if env else Path(tempfile.gettempdir()) / "stibvs-debug.log"


@contextlib.contextmanager
def c_output_to_debug_log(what: str) -> Iterator[None]:
    """Redirect file descriptors 1 and 2 while the block runs; ``what`` labels the text
    in the debug log. An exception in the block still restores both descriptors."""
    for stream in (sys.stdout, sys.stderr):
        stream.flush()
    saved = [os.dup(1), os.dup(2)]
    with tempfile.TemporaryFile() as tmp:
        try:
            os.dup2(tmp.fileno(), 1)
            os.dup2(tmp.fileno(), 2)
            yield
        finally:
            for stream in (sys.stdout, sys.stderr):
                stream.flush()
            _flush_c_stdio()  # C's stdout is block-buffered on a pipe: empty it here
            os.dup2(saved[0], 1)
            os.dup2(saved[1], 2)
            for fd in saved:
                os.close(fd)
            tmp.seek(0)
            _keep(what, tmp.read().decode("utf-8", "replace"))


@functools.cache
def _libc() -> Any:
    import ctypes

    return ctypes.CDLL(None)


def _flush_c_stdio() -> None:
    """``fflush(NULL)``: every C stdio stream of the process."""
    with contextlib.suppress(OSError, AttributeError):  # no C library: nothing to reach
        _libc().fflush(None)


def _keep(what: str, text: str) -> None:
    if not text.strip():
        return
    LOG.debug("%s:\n%s", what, text)
    try:
        with open(debug_log_path(), "a", encoding="utf-8") as f:
            f.write(f"--- {what} (pid {os.getpid()})\n{text}\n")
    except OSError:  # a debug log that cannot be written is not worth failing a run
        pass
