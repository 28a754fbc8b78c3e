"""The documentation names only what exists: every dotted name of the project's packages
(``replay.stack.trigger``, ``:func:`verify.audits.lemma2```) and every path of the
repository in the README, in ``docs/`` and in the package code's docstrings and comments
resolves, and every flag of the commands appears in ``docs/cli.md``."""

from __future__ import annotations

import argparse
import importlib
import re
from collections.abc import Iterator
from pathlib import Path

import pytest

from verify.workflows.cli_reference import COMMANDS, command_parser

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("replay", "verify", "sim_recorder")
DOTTED = re.compile(r"(?<![\w./-])((?:replay|verify|sim_recorder)(?:\.[A-Za-z_]\w*)+)")
# a repository path: a top-level folder of ours, then a path with a file ending or a slash
PATH = re.compile(r"(?<![\w./-])((?:replay|verify|sim_recorder|datasets|tests|bench|docs)"
                  r"/[\w./*-]*[\w*/])")

PLACEHOLDER = re.compile(r"(?<![\w-])[A-Z][A-Z0-9_]*(?![\w-])")


def documents() -> Iterator[Path]:
    yield ROOT / "README.md"
    yield ROOT / "CHANGELOG.md"
    yield from sorted((ROOT / "docs").glob("*.md"))


def sources() -> Iterator[Path]:
    for pkg in PACKAGES:
        yield from sorted((ROOT / pkg).rglob("*.py"))


def resolves(name: str) -> bool:
    """``name`` is a module, or an attribute chain of the longest module prefix of it."""
    parts = name.split(".")
    for cut in range(len(parts), 0, -1):
        try:
            obj: object = importlib.import_module(".".join(parts[:cut]))
        except ImportError:
            continue
        for attr in parts[cut:]:
            if not hasattr(obj, attr):
                return False
            obj = getattr(obj, attr)
        return True
    return False


def path_exists(text: str) -> bool:
    """``text`` names a file or folder of the repository; a segment in capitals (``NAME``,
    ``OUT``) is a placeholder and matches any name."""
    text = PLACEHOLDER.sub("*", text.rstrip("."))
    if "*" in text:
        return any(ROOT.glob(text))
    return (ROOT / text).exists()


def references(path: Path) -> Iterator[tuple[int, str, str]]:
    """(line, kind, reference) of every dotted name and repository path in ``path``."""
    for no, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
        for m in DOTTED.finditer(line):
            name = m.group(1).rstrip(".")
            if name.endswith((".py", ".toml", ".md", ".mcap", ".c", ".msg")):
                continue  # a file name written with dots, checked as a path
            yield no, "name", name
        for m in PATH.finditer(line):
            yield no, "path", m.group(1)


def broken(paths: Iterator[Path]) -> list[str]:
    out = []
    for path in paths:
        for no, kind, ref in references(path):
            ok = resolves(ref) if kind == "name" else path_exists(ref)
            if not ok:
                out.append(f"{path.relative_to(ROOT)}:{no}: {kind} {ref}")
    return out


def test_documents_name_what_exists() -> None:
    assert broken(p for p in documents() if p.exists()) == []


def test_docstrings_and_comments_name_what_exists() -> None:
    assert broken(sources()) == []


def test_the_checker_finds_a_broken_reference(tmp_path: Path) -> None:
    doc = tmp_path / "x.md"
    doc.write_text("see `replay.no_such_module` and replay/no/such/file.py and "
                   "`replay.resources.resolve`\n", encoding="utf-8")
    found = [ref for _, _, ref in references(doc)]
    assert found == ["replay.no_such_module", "replay.resources.resolve",
                     "replay/no/such/file.py"]
    assert [r for r in found if not (resolves(r) or path_exists(r))] == [
        "replay.no_such_module", "replay/no/such/file.py"]


def flags(ap: argparse.ArgumentParser) -> Iterator[str]:
    for action in ap._actions:  # argparse has no public accessor for its actions
        if isinstance(action, argparse._SubParsersAction):
            for sub in action.choices.values():
                yield from flags(sub)
        for opt in action.option_strings:
            if opt.startswith("--") and opt != "--help":
                yield opt


@pytest.mark.parametrize("command", COMMANDS)
def test_every_flag_is_in_the_cli_reference(command: str) -> None:
    text = (ROOT / "docs" / "cli.md").read_text(encoding="utf-8")
    missing = sorted({f for f in flags(command_parser(command))
                      if not re.search(rf"`{re.escape(f)}[` =]", text)})
    assert missing == [], f"{command} flags missing from docs/cli.md"
