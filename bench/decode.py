"""Frame decode benchmarks on a 640x480 JPEG of the synthetic marker bag: OpenCV's decode
alone, the project's one conversion (``replay.log.image.to_array``: the format check and
fd 2 taken around the decoder to catch its warnings) and that capture alone, in
microseconds; and the search of a goal frame for a marker of any dictionary
(``replay.stack.tracking.aruco.find_markers``, ten dictionaries) in milliseconds."""

from __future__ import annotations

import time
from collections.abc import Callable

import cv2
import numpy as np

from replay.log.image import DECODER, to_array
from replay.plants.bags.synth import CAMERAS, Renderer, board, poses
from replay.stack.tracking.aruco import find_markers


def _median_us(fn: Callable[[], object], calls: int) -> float:
    times = []
    for _ in range(calls):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times)) * 1e6


def bench_decode(calls: int = 400) -> list[dict[str, object]]:
    """Median us per frame of the decode with and without the warning capture."""
    gray = Renderer(CAMERAS["pinhole"], board("one", "DICT_5X5_1000", 317)).draw(poses(10)[5])
    data = bytes(cv2.imencode(".jpg", gray, [cv2.IMWRITE_JPEG_QUALITY, 92])[1].tobytes())
    buf = np.frombuffer(data, np.uint8)
    plain = _median_us(lambda: cv2.imdecode(buf, cv2.IMREAD_UNCHANGED), calls)
    checked = _median_us(lambda: to_array(data, "jpeg"), calls)
    capture = _median_us(lambda: DECODER.run(lambda: None), calls)
    search = _median_us(lambda: find_markers(gray), 20) / 1e3
    return [
        {"name": "decode_jpeg_640_us", "value": plain, "unit": "us (cv2.imdecode)"},
        {"name": "decode_jpeg_640_checked_us", "value": checked,
         "unit": "us (to_array: warnings captured)"},
        {"name": "decode_capture_us", "value": capture, "unit": "us (fd 2 taken and given back)"},
        {"name": "marker_search_640_ms", "value": search, "unit": "ms (ten dictionaries)"},
    ]


if __name__ == "__main__":
    for row in bench_decode():
        print(f"{row['name']}: {row['value']:.3f} {row['unit']}")
