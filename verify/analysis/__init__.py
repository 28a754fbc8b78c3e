"""Analyses over several runs: the policy comparison (:mod:`verify.analysis.compare`), the
calibration of the certified policy's disturbance model
(:mod:`verify.analysis.calibrate`) and what stands in the way of an approach-phase
certificate (:mod:`verify.analysis.limits`)."""

from verify.analysis.compare import CompareRow, write_compare

__all__ = ["CompareRow", "write_compare"]
