"""The marker search without a dictionary: every dictionary of SEARCHED, each quad given
to the dictionary whose code it matches (a marker read by two dictionaries goes home)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from replay.errors import ConfigError
from replay.stack.tracking import aruco


def _image(name: str, marker_id: int, px: int = 160) -> np.ndarray:
    d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, name))
    m = cv2.aruco.generateImageMarker(d, marker_id, px)
    return np.asarray(cv2.copyMakeBorder(m, 40, 40, 40, 40, cv2.BORDER_CONSTANT, value=255))


def _sample(name: str) -> list[int]:
    n = int(aruco.dictionary(name).bytesList.shape[0])
    return sorted({*range(0, n, max(n // 40, 1)), n - 1})


def test_small_sets_are_prefixes_of_the_1000_sets() -> None:
    for small, large in (("DICT_4X4_50", "DICT_4X4_1000"), ("DICT_5X5_100", "DICT_5X5_1000"),
                         ("DICT_6X6_250", "DICT_6X6_1000"), ("DICT_7X7_250", "DICT_7X7_1000")):
        a, b = aruco.dictionary(small).bytesList, aruco.dictionary(large).bytesList
        assert np.array_equal(a, b[: len(a)])


def test_every_searched_dictionary_is_found_with_its_id() -> None:
    """Each sampled marker of each dictionary is found in its own dictionary with its own
    id (searched in the order of its family), also where another dictionary reads the same
    quad too (such cases exist: the test checks that it met some)."""
    crossed = 0
    for name in aruco.SEARCHED:
        family = "apriltag" if "APRILTAG" in name else "aruco"
        for i in _sample(name):
            gray = _image(name, i)
            others = [n for n in aruco.SEARCHED if n != name
                      and aruco.detect(aruco.detector(n), gray)]
            crossed += bool(others)
            found = aruco.find_markers(gray, aruco.FAMILY_ORDER[family])
            assert found is not None, (name, i)
            assert (found.dictionary, sorted(found.markers)) == (name, [i]), (name, i, others)
    assert crossed >= 5


def test_a_shared_code_goes_to_the_family_searched_first() -> None:
    """16h5 id 16 is 4X4_1000 id 227 (the same cells): the search order decides."""
    gray = _image("DICT_APRILTAG_16h5", 16)
    tag = aruco.find_markers(gray, aruco.FAMILY_ORDER["apriltag"])
    mark = aruco.find_markers(gray, aruco.FAMILY_ORDER["aruco"])
    assert tag is not None and mark is not None
    assert (tag.dictionary, list(tag.markers)) == ("DICT_APRILTAG_16h5", [16])
    assert (mark.dictionary, list(mark.markers)) == ("DICT_4X4_1000", [227])


def test_dictionary_names_in_any_spelling() -> None:
    assert aruco.canonical_name("5x5_1000") == "DICT_5X5_1000"
    assert aruco.canonical_name("DICT_APRILTAG_36H11") == "DICT_APRILTAG_36h11"
    assert aruco.canonical_name("apriltag_16h5") == "DICT_APRILTAG_16h5"
    with pytest.raises(ConfigError, match=r"marker dictionary 'DICT_9X9' is not one of "
                                          r"DICT_4X4_100, .*DICT_ARUCO_ORIGINAL"):
        aruco.canonical_name("DICT_9X9")


def test_nothing_found_is_none() -> None:
    assert aruco.find_markers(np.full((120, 160), 200, np.uint8)) is None
