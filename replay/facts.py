"""What a command has learnt so far about its input (the format, the topics with their
types, the number of frames, the tracker), for the one JSON object ``--json`` prints
also when the command fails: the places that find a fact out :func:`learn` it, and the
command line collects them (:func:`collecting`). Outside :func:`collecting`,
:func:`learn` does nothing."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from contextvars import ContextVar

from replay.types import JsonValue

_FACTS: ContextVar[dict[str, JsonValue] | None] = ContextVar("stibvs_facts", default=None)


def learn(**facts: JsonValue) -> None:
    """Add ``facts`` to the facts being collected (a later value replaces an earlier)."""
    current = _FACTS.get()
    if current is not None:
        current.update(facts)


@contextlib.contextmanager
def collecting() -> Iterator[dict[str, JsonValue]]:
    """Collect what :func:`learn` is told while the block runs, into the dict yielded."""
    facts: dict[str, JsonValue] = {}
    token = _FACTS.set(facts)
    try:
        yield facts
    finally:
        _FACTS.reset(token)
