"""Frames that must not count as decoded: a JPEG whose decoder warns (the warning is the
error's message and is not printed), a format that is not supported."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from replay.log.image import DECODER, ImageError, compression, to_array
from replay.plants.bags.synth import CAMERAS, Renderer, board, corrupted, poses


@pytest.fixture(scope="module")
def jpeg() -> bytes:
    img = Renderer(CAMERAS["pinhole"], board()).draw(poses(10)[5])
    return bytes(cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 92])[1].tobytes())


def test_a_warning_decoder_is_a_decode_failure(jpeg: bytes,
                                               capfd: pytest.CaptureFixture[str]) -> None:
    bad = corrupted(jpeg)
    assert cv2.imdecode(np.frombuffer(bad, np.uint8), cv2.IMREAD_UNCHANGED) is not None
    capfd.readouterr()
    with pytest.raises(ImageError) as err:
        to_array(bad, "jpeg")
    assert str(err.value) == ("jpeg frame: the decoder warns: Corrupt JPEG data: premature "
                              f"end of data segment ({len(bad)} bytes)")
    out, errtext = capfd.readouterr()
    assert "Corrupt JPEG" not in out + errtext
    assert to_array(jpeg, "jpeg").shape == (480, 640)  # the next frame decodes


def test_other_writers_of_stderr_are_kept(capfd: pytest.CaptureFixture[str]) -> None:
    import os

    capfd.readouterr()
    os.write(2, b"before\n")
    _, text = DECODER.run(lambda: os.write(2, b"inside\n"))
    os.write(2, b"after\n")
    assert text == "inside"
    assert capfd.readouterr().err == "before\nafter\n"


@pytest.mark.parametrize(("fmt", "data", "message"), [
    ("qoi", b"qoif\x00\x00\x01\x00", "qoi is not a supported CompressedImage format; "
     "supported: jpeg, png (also as 'bgr8; jpeg compressed bgr8'), or an Image of bgr8, "),
    ("16UC1; compressedDepth png", b"\x00" * 12 + b"\x89PNG",
     "16UC1; compressedDepth png is not a supported CompressedImage format; supported: "),
    ("", b"\x00\x01\x02\x03", "'' is not a supported CompressedImage format"),
])
def test_unsupported_formats_are_named(fmt: str, data: bytes, message: str) -> None:
    with pytest.raises(ImageError) as err:
        to_array(data, fmt)
    assert str(err.value).startswith(message)


def test_compression_names(jpeg: bytes) -> None:
    assert compression("jpg") == compression("bgr8; jpeg compressed bgr8") == "jpeg"
    assert compression("rgb8; png compressed rgb8") == "png"
    assert compression("", np.frombuffer(jpeg, np.uint8)) == "jpeg"
    assert to_array(jpeg, "").shape == (480, 640)
