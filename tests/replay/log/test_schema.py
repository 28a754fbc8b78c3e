"""The parsed message types: cached on disk, the same as a fresh parse."""

from __future__ import annotations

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
    files = list(tmp_path.glob("msgtypes-*.pickle"))
    assert len(files) == 1
    assert first == fresh_parse()
    assert schema.parsed_types() == first  # from the file
    assert set(first) >= set(schema.STANDARD_TYPES) | set(schema.PROJECT_TYPES)


def test_corrupt_cache_parsed_again(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("STIBVS_CACHE_DIR", str(tmp_path))
    schema.parsed_types()
    (path,) = tmp_path.glob("msgtypes-*.pickle")
    path.write_bytes(b"\x80\x04not a pickle")
    assert schema.parsed_types() == fresh_parse()
    assert path.read_bytes() != b"\x80\x04not a pickle"  # replaced


def test_unwritable_cache_still_parses(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    blocker = tmp_path / "not-a-dir"
    blocker.write_text("a file where the cache directory would be")
    monkeypatch.setenv("STIBVS_CACHE_DIR", str(blocker))
    assert schema.parsed_types() == fresh_parse()
    assert blocker.read_text() == "a file where the cache directory would be"
