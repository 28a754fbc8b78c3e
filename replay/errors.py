"""The replay package's exception types (one per concern, wrapped at the boundary)."""

from __future__ import annotations


class StibvsError(Exception):
    """Base of every error stibvs reports as a one-line message."""


class ConfigError(StibvsError):
    """A scenario, topic map, budget or platform file that does not validate."""


class LogError(StibvsError):
    """A log that cannot be read: missing, empty, foreign, truncated or corrupt."""


class NothingTracked(StibvsError):
    """A replay that cannot track anything (the goal frame, every frame): exit code 3."""
