"""Benchmarks (make bench), run from a checkout: :data:`ROOT` is the repository, where
the results and the benchmark's own recordings (``out/bench``) are written."""

from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

__all__ = ["ROOT"]
