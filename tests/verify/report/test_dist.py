"""The Dask scheduler is an extra (``stibvs[dist]``): without it, one clear error."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

from verify.errors import VerifyError
from verify.report.build import build_report


def test_cluster_without_dask_names_the_extra(
    recorded_log: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setitem(sys.modules, "distributed", None)  # import distributed -> ImportError
    with pytest.raises(VerifyError, match=r"stibvs\[dist\]"):
        build_report([recorded_log], tmp_path / "rep", scheduler="local-cluster")
