"""Registries of the things users add: one :class:`Registry` per kind (policies, trackers,
plants, audits, readers), filled by the built-in modules and by third-party packages
through entry points (group ``stibvs.<kind>``, e.g. ``stibvs.plants``).

A built-in is registered either with its object (:meth:`Registry.register`) or, so that
listing names costs no import, by its module path (:meth:`Registry.add`,
``"replay.stack.policies:periodic"``). An entry point names an object the same way
(``pkg.module:factory``). Both are loaded the first time that entry is asked for, so a
command (and its ``--help``) pays only for what it uses. A name registered twice is an
error; an entry that fails to load is reported with its name and its cause when it is
asked for, not when another entry is. The installed entry points are read once per
process for every group (:func:`installed_points`): each read scans every distribution's
metadata, and the registries of one command would otherwise scan them once each.
"""

from __future__ import annotations

import importlib.metadata
from collections.abc import Callable
from dataclasses import dataclass
from typing import Generic, Protocol, TypeVar

from replay.errors import ConfigError

T = TypeVar("T")


@dataclass(frozen=True)
class Entry(Generic[T]):
    """One registered item: its name, a one-line description, and the object."""

    name: str
    description: str
    obj: T
    source: str = "built-in"


@dataclass(frozen=True)
class Listing:
    """A name as ``--help`` and the docs table show it, without loading the object."""

    name: str
    description: str
    source: str


_POINTS: importlib.metadata.SelectableGroups | None = None


def installed_points(group: str) -> list[importlib.metadata.EntryPoint]:
    """The entry points of ``group``, as ``importlib.metadata.entry_points(group=group)``
    gives them, from one scan of the installed distributions per process."""
    global _POINTS
    if _POINTS is None:
        _POINTS = importlib.metadata.entry_points()  # every group (the call's own scan)
    return list(_POINTS.select(group=group))


@dataclass(frozen=True)
class _Pending:
    point: importlib.metadata.EntryPoint
    description: str
    source: str


class Registry(Generic[T]):
    """Named items of one kind. ``kind`` names them in messages ("plant", "policy")."""

    def __init__(self, kind: str, group: str) -> None:
        self.kind = kind
        self.group = group
        self._order: list[str] = []  # built-ins in registration order, then plugins
        self._entries: dict[str, Entry[T]] = {}
        self._pending: dict[str, _Pending] = {}  # not loaded yet
        self._discovered = False

    def _claim(self, name: str, source: str) -> None:
        if name in self._order:
            raise ConfigError(f"{self.kind} {name!r} is registered twice ({source})")
        self._order.append(name)

    def register(self, name: str, obj: T, description: str = "", source: str = "built-in") -> T:
        """Add ``obj`` under ``name``; returns it (usable as a decorator's body)."""
        self._claim(name, source)
        self._entries[name] = Entry(name, description, obj, source)
        return obj

    def add(self, name: str, target: str, description: str) -> None:
        """Register the built-in ``target`` (``"package.module:attribute"``) under ``name``
        without importing it: it is imported the first time ``name`` is asked for."""
        self._claim(name, target)
        point = importlib.metadata.EntryPoint(name, target, self.group)
        self._pending[name] = _Pending(point, description, "built-in")

    def decorator(self, name: str, description: str = "") -> Callable[[T], T]:
        """``@REGISTRY.decorator("name", "what it is")`` over a class or function."""
        return lambda obj: self.register(name, obj, description)

    def _discover(self) -> None:
        if self._discovered:
            return
        self._discovered = True
        for ep in installed_points(self.group):
            if ep.name in self._order:
                continue  # a built-in (or an earlier distribution) keeps its name
            dist = ep.dist.name if ep.dist is not None else ep.module
            self._order.append(ep.name)
            self._pending[ep.name] = _Pending(ep, f"from the {dist} package",
                                              f"entry point {ep.value}")

    def _load(self, name: str) -> None:
        pending = self._pending.pop(name)
        ep = pending.point
        try:
            obj = ep.load()
        except Exception as err:  # any failure of a plugin's code becomes one line
            self._pending[name] = pending
            raise ConfigError(f"{self.kind} {name!r} ({ep.value}) failed to load: "
                              f"{type(err).__name__}: {err}") from err
        doc = (getattr(obj, "__doc__", None) or "").strip().splitlines()
        description = pending.description
        if pending.source != "built-in" and doc:
            description = doc[0]
        self._entries[name] = Entry(name, description, obj, pending.source)

    def names(self) -> list[str]:
        """Every name, importing nothing: the built-ins in order, then the entry points."""
        self._discover()
        return list(self._order)

    def listing(self) -> list[Listing]:
        """Every name with its description and source, importing nothing (``--help``)."""
        out: list[Listing] = []
        for name in self.names():
            e = self._entries.get(name) or self._pending[name]
            out.append(Listing(name, e.description, e.source))
        return out

    def entry(self, name: str) -> Entry[T]:
        """The entry called ``name`` (importing its module if needed)."""
        self._discover()
        if name in self._pending:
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
        """Every entry, every module loaded (the docs table, ``stibvs-verify audit``)."""
        return [self.entry(n) for n in self.names()]


class Described(Protocol):
    """What a :class:`RegistryView` reader takes of an entry."""

    @property
    def description(self) -> str: ...


class RegistryView(Protocol):
    """A registry of any kind of object, read for its names (``--help``, the docs table):
    every :class:`Registry` is one."""

    @property
    def kind(self) -> str: ...
    @property
    def group(self) -> str: ...
    def names(self) -> list[str]: ...
    def listing(self) -> list[Listing]: ...
    def entry(self, name: str) -> Described: ...
