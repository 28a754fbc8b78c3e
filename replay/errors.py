"""The replay package's exception types (one per concern, wrapped at the boundary)."""

from __future__ import annotations


class StibvsError(Exception):
    """Base of every error stibvs reports as a one-line message."""


class ConfigError(StibvsError):
    """A scenario, topic map, budget or platform file that does not validate."""


class LogError(StibvsError):
    """A log that cannot be read: missing, empty, foreign, truncated or corrupt."""


class ForeignLogError(LogError):
    """A readable MCAP file that is not an stibvs log (another profile): a real robot's
    bag, for instance, which the bag reader may open instead."""


class NothingTracked(StibvsError):
    """A replay that cannot track anything (the goal frame, every frame): exit code 3."""


def short_list(items: list[str], limit: int = 20) -> str:
    """``items`` joined for a one-line message: all of them, or the first ``limit`` and
    how many more (a bag may have 90 topics)."""
    if len(items) <= limit:
        return ", ".join(items)
    return f"{', '.join(items[:limit])} and {len(items) - limit} more ({len(items)} in all)"


def one_line(err: BaseException, limit: int = 300) -> str:
    """A third-party exception for a one-line message: ``Type: text`` with its line
    breaks and runs of spaces as one space, cut at ``limit`` characters (a parser's
    message may quote a whole definition over many lines)."""
    text = " ".join(f"{type(err).__name__}: {err}".split())
    return text if len(text) <= limit else text[:limit - 3] + "..."
