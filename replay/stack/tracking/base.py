"""The visual tracking algorithm (VTA) interface."""

from __future__ import annotations

from abc import ABC, abstractmethod

from replay.types import F64, Observation, TrackResult


class Tracker(ABC):
    """Image (or measured features) and the predicted features -> a :class:`TrackResult`.

    Points keep a stable order (the order of s*). Implementations never raise on a bad
    image: a black, blank, garbled or wrong-sized frame is ``status = "bad_image"`` or
    ``"lost"`` with per-point ``valid`` flags.
    """

    name: str = ""

    @abstractmethod
    def track(self, obs: Observation, predicted: F64 | None) -> TrackResult:
        """Track the target in ``obs``; ``predicted`` is s_hat(k | k_i) [px] when known."""
