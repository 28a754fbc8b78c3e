"""The one validation layer (replay.config.validate): every file kind's faults as one line
naming the file, the key path, the value and the reason."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Literal

import pytest
from pydantic import Field

from replay.config.topicmap import topic_map_from_dict
from replay.config.validate import Table, load_model, model_from_dict
from replay.errors import ConfigError


class Inner(Table):
    gain: float = Field(gt=0.0, le=2.0)
    mode: Literal["a", "b"]


class Toy(Table):
    name: str
    count: int = Field(ge=0, le=9)
    pair: tuple[float, ...] = Field(min_length=2, max_length=2)
    inner: Inner
    extra_key: float = Field(default=1.0, ge=0.0)  # a key added later, with a default


GOOD: dict[str, Any] = {"format": 1, "name": "t", "count": 3, "pair": [1, 2.5],
                        "inner": {"gain": 1, "mode": "a"}}


def test_a_toy_model_validates_into_a_frozen_record() -> None:
    t = model_from_dict(GOOD, Toy, "toy.toml")
    assert t.pair == (1.0, 2.5) and isinstance(t.inner.gain, float) and t.extra_key == 1.0


@pytest.mark.parametrize(("change", "message"), [
    ({"count": 10}, "toy.toml: key 'count' = 10 is out of range [0, 9]"),
    ({"count": "3"}, "toy.toml: key 'count' must be an integer, got str"),
    ({"pair": [1.0]}, "toy.toml: key 'pair' must be a list of 2 numbers"),
    ({"pair": [1.0, True]}, "toy.toml: key 'pair[1]' must be a number, got bool"),
    ({"inner": {"gain": 0.0, "mode": "a"}}, "toy.toml: key 'inner.gain' = 0.0 is out of range "
                                             "(0, 2]"),
    ({"inner": {"gain": 1.0, "mode": "c"}}, "toy.toml: key 'inner.mode' = 'c' is not one of a, b"),
    ({"inner": {"gain": 1.0}}, "toy.toml: missing key 'inner.mode'"),
    ({"inner": {"gain": 1.0, "mode": "a", "x": 1}},
     "toy.toml: unknown key 'inner.x' (allowed: gain, mode)"),
    ({"extra_key": -1.0}, "toy.toml: key 'extra_key' = -1.0 is out of range [0, inf]"),
    ({"bogus": 1}, "toy.toml: unknown key 'bogus' (allowed: count, extra_key, format, inner, "
                   "name, pair)"),
    ({"format": 2}, "toy.toml: key 'format' = 2, only format 1 is known"),
])
def test_each_fault_is_one_exact_line(change: dict[str, Any], message: str) -> None:
    with pytest.raises(ConfigError) as err:
        model_from_dict({**GOOD, **change}, Toy, "toy.toml")
    assert str(err.value) == message


def test_missing_table_and_not_a_table(tmp_path: Path) -> None:
    d = {k: v for k, v in GOOD.items() if k != "inner"}
    with pytest.raises(ConfigError, match=r"^toy\.toml: missing table \[inner\]$"):
        model_from_dict(d, Toy, "toy.toml")
    with pytest.raises(ConfigError, match="key 'inner' must be a table, got int"):
        model_from_dict({**GOOD, "inner": 3}, Toy, "toy.toml")
    p = tmp_path / "toy.toml"
    p.write_text('format = 1\nname = "t"\ncount = 3\npair = [1, 2]\n[inner]\ngain = 9\n'
                 'mode = "a"\n')
    with pytest.raises(ConfigError, match=f"^{p}: key 'inner.gain' = 9 is out of range"):
        load_model(p, Toy)


def test_topic_map_marker_table() -> None:
    with pytest.raises(ConfigError) as err:
        topic_map_from_dict({"format": 1, "image_topic": "/a", "marker": {"ids": [1, 2]}}, "m")
    assert str(err.value) == "m: key 'marker.ids' = (1, 2) must be a list of 0, 1 or 4 ids"
    tm = topic_map_from_dict({"format": 1, "image_topic": "/a", "marker": {"ids": [7]}}, "m")
    assert tm.marker.ids == (7,) and tm.marker.dictionary == ""


@pytest.mark.parametrize(("intr", "needle"), [
    (3, "key 'intrinsics' must be a table, got int"),
    ({"width": 100, "height": 100}, "give one of 'intrinsics.k' and 'intrinsics.focal_px'"),
    ({"width": 100, "height": 100, "k": [1.0] * 8},
     "key 'intrinsics.k' must be a list of 9 numbers"),
    ({"width": 100, "height": 100, "focal_px": 9.0, "distortion_model": "fisheye"},
     "key 'intrinsics.distortion_model' = 'fisheye' is not one of plumb_bob, "
     "rational_polynomial, equidistant, none"),
    ({"width": 10, "height": 100, "focal_px": 3.0},
     "key 'intrinsics.width' = 10 is out of range [16, 8192]"),
    ({"width": 100, "height": 100, "focal_px": 3.0, "k1": 0.1},
     "unknown key 'intrinsics.k1' (allowed: distortion, distortion_model, focal_px, height, "
     "k, width)"),
])
def test_topic_map_optional_table(intr: Any, needle: str) -> None:
    with pytest.raises(ConfigError) as err:
        topic_map_from_dict({"format": 1, "image_topic": "/a", "intrinsics": intr}, "map.toml")
    assert str(err.value) == f"map.toml: {needle}"

