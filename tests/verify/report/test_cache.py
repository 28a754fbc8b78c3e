"""The report's cache holds data only: an analysis goes in and comes out the same (arrays,
bytes, paths, tuples, integer keys, the nested dataclasses), and a cache entry crafted to
run code (a pickle under the entry's name, an ``.npz`` with an object array, a JSON entry
naming another class) is not executed: it is a miss, and the log is analysed again."""

from __future__ import annotations

import io
import json
import pickle
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from verify.analysis.compare import CompareRow
from verify.report.cache import ReportCache, encode
from verify.report.model import LogAnalysis, ReportFigure


def analysis() -> LogAnalysis:
    rng = np.random.default_rng(3)
    feats = rng.normal(0, 50, (7, 8))
    row = CompareRow("a.mcap", "paper", "self", 7, 3, 3, 0.5, 1.0, "", "", 1.5, "tracked",
                     True, 2.0, 0.5, 0.5, 0.5, 0.5)
    fig = ReportFigure("a", "features", Path("figs/a-features.png"),
                       {"d_hist": {1: 2, 3: 1}, "s": feats[:, 0], "labels": ["u", "v"],
                        "x": 1.5, "nan": float("nan")},
                       Path("figs/a-features.js"), 320)
    return LogAnalysis(
        path="/logs/a.mcap", scenario="paper", policy="self", worker="local:1",
        summary={"steps": 7, "reduction": 0.5, "ok": True, "name": "a"},
        audits={"lemma2": {"name": "lemma2", "passed": False, "verdict": "fail",
                           "summary": "x", "numbers": {"max": 2.5}, "steps": [1, 4],
                           "rows": 3, "source": "tracked"}},
        intervals=[{"k": 0, "d": 3}], lemma2_rows=[{"k": 1, "ratio": float("inf")}],
        arrays={"features": feats, "errors": feats - 1.0, "feature_source": "tracked",
                "flags": (rng.random(7) > 0.5).astype(float), "truth_features": None,
                "residuals": {"tracked": rng.random(6)}, "has_frames": True},
        scene={"dt": 0.05, "goal": [1.0, 2.0], "u_bounds": [-80.0, 80.0],
               "v_bounds": [-60.0, 60.0], "xi_bar": 0.28, "size": (160, 120)},
        energy={"vta": 1.5}, notes=["a note"], audit_ms_total=3.5,
        files={"figs/a-features.png": b"\x89PNG\r\n\x1a\n" + bytes(range(256))},
        figures=[fig], thumbs={0: "thumbs/a-0.png", 3: "thumbs/a-3.png"},
        thumb_size=(80, 60), compare=row)


def _same(a: Any, b: Any) -> None:
    """Equal as the cache writes them: the same JSON and the same arrays, bit for bit."""
    xa: list[np.ndarray] = []
    xb: list[np.ndarray] = []
    assert json.dumps(encode(a, xa)) == json.dumps(encode(b, xb))
    assert len(xa) == len(xb)
    for p, q in zip(xa, xb, strict=True):
        assert p.dtype == q.dtype and np.array_equal(p, q, equal_nan=True)


def test_an_analysis_comes_back_the_same(tmp_path: Path) -> None:
    cache = ReportCache(tmp_path, None)
    a = analysis()
    cache.put("k", a)
    assert [p.name for p in (tmp_path / ".cache").iterdir()] == ["k.npz"]
    got = cache.get("k")
    assert isinstance(got, LogAnalysis)
    _same(a, got)
    assert got.thumbs == {0: "thumbs/a-0.png", 3: "thumbs/a-3.png"}
    assert got.thumb_size == (80, 60) and got.scene["size"] == (160, 120)
    assert got.figures[0].path == Path("figs/a-features.png")
    assert got.figures[0].data["d_hist"] == {1: 2, 3: 1}
    assert got.files == a.files and isinstance(got.compare, CompareRow)
    assert np.array_equal(got.arrays["features"], a.arrays["features"])
    with zipfile.ZipFile(tmp_path / ".cache" / "k.npz") as z:  # numeric arrays only
        for name in z.namelist():
            with z.open(name) as f:
                arr = np.lib.format.read_array(f, allow_pickle=False)
            assert not arr.dtype.hasobject


class _RunsCode:
    """A pickle that creates ``marker`` when it is loaded."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self) -> tuple[object, tuple[str, str]]:
        return open, (str(self.marker), "w")


def _npz(**arrays: Any) -> bytes:
    out = io.BytesIO()
    np.savez(out, **arrays)
    return out.getvalue()


def test_a_crafted_entry_runs_no_code(tmp_path: Path) -> None:
    cache = ReportCache(tmp_path, None)
    cache.put("k", analysis())
    marker = tmp_path / "ran"
    payload = pickle.dumps(_RunsCode(marker))
    entry = (tmp_path / ".cache" / "k.npz")
    for bad in (
        payload,  # a pickle under the entry's name
        _npz(entry=np.array([_RunsCode(marker)], dtype=object)),  # an object array
        _npz(entry=np.frombuffer(json.dumps(  # a class that is not an analysis' own
            {"dataclass": "_RunsCode", "fields": {"marker": str(marker)}}).encode(), np.uint8)),
        _npz(entry=np.frombuffer(b'{"dataclass": "LogAnalysis", "fields": {"x": 1}}',
                                 np.uint8)),
        _npz(entry=np.frombuffer(b'{"tuple": [1], "extra": 2}', np.uint8)),
        b"PK\x03\x04 not a zip",
    ):
        entry.write_bytes(bad)
        (tmp_path / ".cache" / "k.pickle").write_bytes(payload)  # the old name, beside it
        assert cache.get("k") is None
        assert not marker.exists()
    pickle.loads(payload)  # the control: unpickling the payload does create the marker
    assert marker.exists()


def test_what_is_not_data_is_not_cached(tmp_path: Path) -> None:
    a = analysis()
    a.notes = [object()]  # type: ignore[list-item]
    with pytest.raises(TypeError, match="cannot cache a object"):
        ReportCache(tmp_path, None).put("k", a)
    assert not (tmp_path / ".cache" / "k.npz").exists()
