"""The one image conversion: a frame as stored in a log or a bag (a ``CompressedImage``'s
JPEG/PNG bytes, or an ``Image``'s raw buffer with its encoding, size, row step and byte
order) to the uint8 array the trackers take (BGR, or mono).

Raw encodings: ``mono8``, ``mono16`` (the high byte is kept), ``rgb8``, ``bgr8``,
``rgba8``, ``bgra8`` (and their ``8UC1``/``8UC3``/``16UC1`` aliases), with rows padded to
``step`` bytes and either endianness. A 16-bit PNG keeps its high byte, an alpha channel
is dropped. A frame that does not convert is an :class:`ImageError` whose message names
the encoding, the size and the fault.

Compressed formats: ``jpeg`` (``jpg``) and ``png``, also as image_transport names them
(``bgr8; jpeg compressed bgr8``); an empty format is taken from the data's magic. Any
other (``qoi``, ``h264``, ``16UC1; compressedDepth png``) is an :class:`ImageError` naming
it and the supported ones. A frame whose decoder warns is not decoded: libjpeg decodes
corrupt entropy-coded data or a cut-off file into a picture and only prints "Corrupt
JPEG data: ..." on the C library's stderr, so file descriptor 2 is sent to a temporary
file while the decoder runs (:class:`DecoderMessages`); what it wrote there is the
:class:`ImageError`'s message, and is not printed.
"""

from __future__ import annotations

import os
import sys
import tempfile
import threading
from collections.abc import Callable
from typing import IO, TypeGuard, TypeVar

import cv2
import numpy as np
from cv2.typing import MatLike
from numpy.typing import NDArray

from replay.errors import LogError
from replay.log.rosmsg import CompressedImage, Frame, Image

U8 = NDArray[np.uint8]
#: the pixels of a raw frame before the conversion to 8 bit
RawPixels = NDArray[np.uint8] | NDArray[np.uint16]
#: raw encoding -> (channels, bytes per channel, conversion to BGR/mono or None)
RAW_ENCODINGS: dict[str, tuple[int, int, int | None]] = {
    "bgr8": (3, 1, None), "8UC3": (3, 1, None), "rgb8": (3, 1, cv2.COLOR_RGB2BGR),
    "mono8": (1, 1, None), "8UC1": (1, 1, None), "bgra8": (4, 1, cv2.COLOR_BGRA2BGR),
    "rgba8": (4, 1, cv2.COLOR_RGBA2BGR), "mono16": (1, 2, None), "16UC1": (1, 2, None),
}


#: the compressions a CompressedImage may use (:func:`compression`)
COMPRESSIONS = ("jpeg", "png")
#: the data's first bytes -> its compression (a frame whose format is empty)
MAGIC = {b"\xff\xd8\xff": "jpeg", b"\x89PNG": "png"}
T = TypeVar("T")


class ImageError(LogError):
    """A frame that does not convert (unknown encoding, short buffer, bad JPEG/PNG)."""


class DecoderMessages:
    """What C code writes on file descriptor 2 while a function runs: fd 2 is pointed at
    an unlinked temporary file for the call and back after it (one call at a time, the
    lock; Python's own ``sys.stderr`` is flushed first so that its text is not taken)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._file: IO[bytes] | None = None

    def run(self, fn: Callable[[], T]) -> tuple[T, str]:
        """``fn()`` and what was written on fd 2 meanwhile (one line, "" for nothing)."""
        with self._lock:
            if self._file is None:
                self._file = tempfile.TemporaryFile()  # noqa: SIM115 - kept for the process
            fd = self._file.fileno()
            sys.stderr.flush()
            saved = os.dup(2)
            os.dup2(fd, 2)
            try:
                out = fn()
            finally:
                os.dup2(saved, 2)
                os.close(saved)
            size = os.lseek(fd, 0, os.SEEK_CUR)
            if size == 0:
                return out, ""
            os.lseek(fd, 0, os.SEEK_SET)
            text = os.read(fd, size).decode("utf-8", "replace")
            os.ftruncate(fd, 0)
            os.lseek(fd, 0, os.SEEK_SET)
        return out, "; ".join(line.strip() for line in text.splitlines() if line.strip())


DECODER = DecoderMessages()


def compression(fmt: str, data: U8 | None = None) -> str:
    """The compression a CompressedImage format names (``jpeg``, ``png``, ``qoi``):
    ``jpg`` is ``jpeg``, ``bgr8; jpeg compressed bgr8`` is ``jpeg``, an empty format is
    read from the data's magic (``""`` when unknown)."""
    f = fmt.strip().lower()
    f = f.split(";", 1)[1].strip() if ";" in f else f
    word = f.split()[0] if f else ""
    if not word and data is not None:
        head = bytes(data[:4])
        word = next((c for m, c in MAGIC.items() if head.startswith(m)), "")
    return "jpeg" if word == "jpg" else word


def describe(encoding: str, width: int, height: int) -> str:
    """``encoding WxH`` for messages (``jpeg``, ``bgr8 640x480``)."""
    return f"{encoding} {width}x{height}" if width > 0 and height > 0 else encoding


def to_array(data: bytes | bytearray | memoryview | U8, encoding: str, width: int = 0,
             height: int = 0, step: int = 0, bigendian: bool = False) -> U8:
    """The frame as a contiguous uint8 array (H, W) or (H, W, 3), BGR (see the module
    docstring). ``encoding`` is a raw encoding or a compressed format (``png``, ``jpeg``,
    ``rgb8; jpeg compressed bgr8``); ``step`` [bytes] 0 = unpadded rows."""
    buf = np.frombuffer(data, dtype=np.uint8) if isinstance(data, bytes | bytearray | memoryview) \
        else np.asarray(data, dtype=np.uint8).reshape(-1)
    if buf.size == 0:
        raise ImageError(f"{describe(encoding, width, height)} frame: no data")
    if encoding in RAW_ENCODINGS:
        return _raw(buf, encoding, width, height, step, bigendian)
    return _compressed(buf, encoding)


def _raw(buf: U8, encoding: str, w: int, h: int, step: int, bigendian: bool) -> U8:
    ch, size, conv = RAW_ENCODINGS[encoding]
    what = describe(encoding, w, h)
    if w <= 0 or h <= 0:
        raise ImageError(f"{what} frame: no size")
    row = w * ch * size
    step = step or row
    if step < row:
        raise ImageError(f"{what} frame: row step {step} bytes < {row}")
    if buf.size < step * (h - 1) + row:
        raise ImageError(f"{what} frame: {buf.size} bytes, expected {step * h}")
    rows = (buf[:h * row].reshape(h, row) if step == row  # unpadded rows: a plain view
            else np.lib.stride_tricks.as_strided(buf, (h, row), (step, 1)))
    px: RawPixels = np.ascontiguousarray(rows)
    if size == 2:
        px = np.right_shift(px.view(np.dtype(">u2" if bigendian else "<u2")).astype(np.uint16), 8)
    a: U8 = px.astype(np.uint8, copy=False).reshape((h, w) if ch == 1 else (h, w, ch))
    if conv is not None:
        a = np.asarray(cv2.cvtColor(a, conv))
    return np.ascontiguousarray(a, dtype=np.uint8)


def _compressed(buf: U8, fmt: str) -> U8:
    if compression(fmt, buf) not in COMPRESSIONS:
        raise ImageError(f"{fmt or repr(fmt)} is not a supported CompressedImage format; "
                         f"supported: {', '.join(COMPRESSIONS)} (also as 'bgr8; jpeg "
                         f"compressed bgr8'), or an Image of {', '.join(RAW_ENCODINGS)}")
    try:
        dec, warned = DECODER.run(lambda: cv2.imdecode(buf, cv2.IMREAD_UNCHANGED))
    except cv2.error as err:
        raise ImageError(f"{fmt} frame: does not decode: {err}") from err
    if warned:
        raise ImageError(f"{fmt} frame: the decoder warns: {warned} ({buf.size} bytes)")
    if dec is None:
        raise ImageError(f"{fmt} frame: does not decode ({buf.size} bytes)")
    out: MatLike = np.asarray(dec)
    if out.dtype == np.uint16:
        out = np.right_shift(out, 8).astype(np.uint8)
    if out.dtype != np.uint8:
        raise ImageError(f"{fmt} frame: pixel type {out.dtype} is not 8 or 16 bit")
    if out.ndim == 3 and out.shape[2] == 4:
        out = np.asarray(cv2.cvtColor(out, cv2.COLOR_BGRA2BGR))
    return np.ascontiguousarray(out, dtype=np.uint8)


def is_raw(msg: Frame) -> TypeGuard[Image]:
    """An ``Image``: the message has an encoding."""
    return hasattr(msg, "encoding")


def is_compressed(msg: Frame) -> TypeGuard[CompressedImage]:
    """A ``CompressedImage``: the message has a format (and no encoding)."""
    return hasattr(msg, "format") and not hasattr(msg, "encoding")


def message_array(msg: Frame) -> U8:
    """A ``sensor_msgs/msg/Image`` or ``CompressedImage`` message as an array (above)."""
    if is_raw(msg):
        return to_array(msg.data, str(msg.encoding), int(msg.width), int(msg.height),
                        int(msg.step), bool(msg.is_bigendian))
    if is_compressed(msg):
        return to_array(msg.data, str(msg.format))
    raise ImageError(f"{type(msg).__name__}: neither an Image (no encoding) nor a "
                     "CompressedImage (no format)")
