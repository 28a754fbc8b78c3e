"""The verify package's exception type, and the loader shared by budget and platform files.

Both files are flat TOML tables, format 1, validated like scenarios (the checkers of
:mod:`replay.config.scenario`): an unknown or missing key, a wrong type or an out-of-range value is
a one-line :class:`VerifyError` naming the file, the key and what is allowed.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from replay.config.scenario import read_toml
from replay.errors import ConfigError, StibvsError

FORMAT = 1


class VerifyError(StibvsError):
    """A budget or platform file that does not validate, or input the gate cannot use."""


def load_table(path: str | Path) -> dict[str, Any]:
    """Read a TOML file; a missing, unreadable or invalid file is a :class:`VerifyError`."""
    try:
        return read_toml(path)
    except ConfigError as err:
        raise VerifyError(str(err)) from err


def validate_table(
    d: Mapping[str, Any], schema: Mapping[str, Callable[..., Any]], where: str
) -> dict[str, Any]:
    """Check ``format = 1`` and every key of ``schema`` (no more, no fewer)."""
    if d.get("format") != FORMAT:
        got = repr(d["format"]) if "format" in d else "missing"
        raise VerifyError(f"{where}: key 'format' is {got}, only format {FORMAT} is known")
    allowed = {"format", *schema}
    for k in d:
        if k not in allowed:
            raise VerifyError(f"{where}: unknown key '{k}' (allowed: {', '.join(sorted(allowed))})")
    out: dict[str, Any] = {}
    for k, check in schema.items():
        if k not in d:
            raise VerifyError(f"{where}: missing key '{k}'")
        try:
            out[k] = check(where, k, d[k])
        except ConfigError as err:
            raise VerifyError(str(err)) from err
    return out
