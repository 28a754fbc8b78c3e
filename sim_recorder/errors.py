"""The recorder's exception type."""

from __future__ import annotations

from replay.errors import StibvsError


class SimError(StibvsError):
    """The PyBullet world cannot be built or rendered as asked (one-line message, exit 2)."""
