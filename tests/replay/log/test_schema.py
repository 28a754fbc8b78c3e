"""The parsed message types: cached on disk as data (JSON), the same as a fresh parse; a
cache file crafted to run code is never loaded."""

from __future__ import annotations

import pickle
from pathlib import Path

import pytest
from rosbags.typesys import get_types_from_msg

from replay.log import schema


def fresh_parse() -> dict[str, object]:
    types: dict[str, object] = {}
    for name, text in schema.msg_texts():
        types.update(get_types_from_msg(text, name))
    return types


def test_parsed_types_cached_equal_fresh(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("STIBVS_CACHE_DIR", str(tmp_path))
    first = schema.parsed_types()
    files = list(tmp_path.glob("msgtypes-*.json"))
    assert len(files) == 1
    assert first == fresh_parse()
    assert schema.parsed_types() == first  # from the file
    assert set(first) >= set(schema.STANDARD_TYPES) | set(schema.PROJECT_TYPES)


def test_corrupt_cache_parsed_again(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("STIBVS_CACHE_DIR", str(tmp_path))
    schema.parsed_types()
    (path,) = tmp_path.glob("msgtypes-*.json")
    for bad in (b"\x80\x04not a pickle", b"{}", b'{"a/msg/B": [[], [["x", [9, "y"]]]]}',
                b'{"a/msg/B": [[], [["x", [1, ["uint8", true]]]]]}', b"[1, 2]"):
        path.write_bytes(bad)
        assert schema.parsed_types() == fresh_parse()
        assert path.read_bytes() != bad  # replaced


def test_unwritable_cache_still_parses(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    blocker = tmp_path / "not-a-dir"
    blocker.write_text("a file where the cache directory would be")
    monkeypatch.setenv("STIBVS_CACHE_DIR", str(blocker))
    assert schema.parsed_types() == fresh_parse()
    assert blocker.read_text() == "a file where the cache directory would be"


class _RunsCode:
    """A pickle that creates ``marker`` when it is loaded."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self) -> tuple[object, tuple[str, str]]:
        return open, (str(self.marker), "w")


def test_a_pickle_in_the_cache_is_not_loaded(tmp_path: Path,
                                             monkeypatch: pytest.MonkeyPatch) -> None:
    """A crafted pickle under the cache file's name (and under a ``.pickle`` name) is
    not executed: the file is read as JSON, fails, and is parsed again."""
    monkeypatch.setenv("STIBVS_CACHE_DIR", str(tmp_path))
    schema.parsed_types()
    (path,) = tmp_path.glob("msgtypes-*.json")
    marker = tmp_path / "ran"
    payload = pickle.dumps(_RunsCode(marker))
    assert b"open" in payload  # the payload does run code when unpickled
    path.write_bytes(payload)
    path.with_suffix(".pickle").write_bytes(payload)
    assert schema.parsed_types() == fresh_parse()
    assert not marker.exists()
    pickle.loads(payload)  # the control: unpickling it creates the marker
    assert marker.exists()
