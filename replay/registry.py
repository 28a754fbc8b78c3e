"""Registries of the things users add: one :class:`Registry` per kind (policies, trackers,
plants, audits, readers), filled by the built-in modules and by third-party packages
through entry points (group ``stibvs.<kind>``, e.g. ``stibvs.plants``).

An entry point names an object (``pkg.module:factory``); it is loaded the first time the
registry is asked for its names or for that entry, so a command pays only for what it
uses. A name registered twice is an error; an entry point that fails to load is reported
with its name and its cause when it is asked for, not when another entry is.
"""

from __future__ import annotations

import importlib.metadata
from collections.abc import Callable
from dataclasses import dataclass
from typing import Generic, TypeVar

from replay.errors import ConfigError

T = TypeVar("T")


@dataclass(frozen=True)
class Entry(Generic[T]):
    """One registered item: its name, a one-line description, and the object."""

    name: str
    description: str
    obj: T
    source: str = "built-in"


class Registry(Generic[T]):
    """Named items of one kind. ``kind`` names them in messages ("plant", "policy")."""

    def __init__(self, kind: str, group: str) -> None:
        self.kind = kind
        self.group = group
        self._entries: dict[str, Entry[T]] = {}
        self._pending: dict[str, importlib.metadata.EntryPoint] | None = None

    def register(self, name: str, obj: T, description: str = "", source: str = "built-in") -> T:
        """Add ``obj`` under ``name``; returns it (usable as a decorator's body)."""
        if name in self._entries:
            raise ConfigError(f"{self.kind} {name!r} is registered twice "
                              f"({self._entries[name].source} and {source})")
        self._entries[name] = Entry(name, description, obj, source)
        return obj

    def decorator(self, name: str, description: str = "") -> Callable[[T], T]:
        """``@REGISTRY.decorator("name", "what it is")`` over a class or function."""
        return lambda obj: self.register(name, obj, description)

    def _discover(self) -> dict[str, importlib.metadata.EntryPoint]:
        if self._pending is None:
            eps = importlib.metadata.entry_points(group=self.group)
            self._pending = {ep.name: ep for ep in eps if ep.name not in self._entries}
        return self._pending

    def _load(self, name: str) -> None:
        ep = self._discover().pop(name)
        try:
            obj = ep.load()
        except Exception as err:  # any failure of third-party code becomes one line
            raise ConfigError(f"{self.kind} {name!r} (entry point {ep.value}) failed to "
                              f"load: {type(err).__name__}: {err}") from err
        doc = (getattr(obj, "__doc__", None) or "").strip().splitlines()
        self.register(name, obj, doc[0] if doc else "", source=f"entry point {ep.value}")

    def names(self) -> list[str]:
        """Every name: the registered ones in order, then those of entry points."""
        return list(self._entries) + [n for n in self._discover() if n not in self._entries]

    def entry(self, name: str) -> Entry[T]:
        """The entry called ``name`` (loading its entry point if needed)."""
        if name not in self._entries and name in self._discover():
            self._load(name)
        if name not in self._entries:
            have = ", ".join(self.names()) or "none"
            raise ConfigError(f"{self.kind} {name!r} is not installed (known: {have})")
        return self._entries[name]

    def get(self, name: str) -> T:
        """The object called ``name``."""
        return self.entry(name).obj

    def __contains__(self, name: object) -> bool:
        return isinstance(name, str) and name in self.names()

    def entries(self) -> list[Entry[T]]:
        """Every entry, entry points loaded (for ``--help`` and the docs table)."""
        return [self.entry(n) for n in self.names()]
