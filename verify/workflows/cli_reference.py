"""The flag tables of ``docs/cli.md``, made from the commands' own argument parsers:
``python -m verify.workflows.cli_reference`` prints them, ``--write [DOC]`` puts each one in
the document between its ``<!-- flags:COMMAND:begin -->``/``<!-- flags:COMMAND:end -->``
markers (a test holds the document equal to the parsers).

Each parser is found through the command's console-script entry point (its module's
``parser()``), so this module imports none of the packages that define the commands.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Iterator
from importlib.metadata import entry_points
from pathlib import Path

DOC = Path("docs") / "cli.md"
COMMANDS = ("stibvs-record", "stibvs-replay", "stibvs-verify", "stibvs-scenario")


def command_parser(command: str) -> argparse.ArgumentParser:
    """The parser of ``command``: ``parser()`` of the module its console script runs."""
    (ep,) = entry_points(group="console_scripts", name=command)
    build = importlib.import_module(ep.module).parser
    ap = build()
    if not isinstance(ap, argparse.ArgumentParser):
        raise TypeError(f"{ep.module}.parser() returned {type(ap).__name__}")
    return ap


def markers(command: str) -> tuple[str, str]:
    return f"<!-- flags:{command}:begin -->", f"<!-- flags:{command}:end -->"


def cell(text: str) -> str:
    return " ".join(text.replace("|", "\\|").split())


def rows(ap: argparse.ArgumentParser, where: str) -> Iterator[str]:
    """One table row per option of ``ap`` (then of each sub-command, named in ``where``)."""
    subs: list[tuple[str, argparse.ArgumentParser]] = []
    for action in ap._actions:  # argparse has no public accessor for a parser's actions
        if isinstance(action, argparse._SubParsersAction):
            subs += [(name, sub) for name, sub in action.choices.items()]
            continue
        if not action.option_strings or action.help == argparse.SUPPRESS:
            continue
        if "--help" in action.option_strings:
            continue
        names = ", ".join(f"`{o}`" for o in action.option_strings)
        default = action.default
        shown = "" if default in (None, False, argparse.SUPPRESS) else f" (default `{default}`)"
        help_text = action.help or ""
        listed = action.choices and not any(str(c) in help_text for c in action.choices)
        choices = f" (one of: {', '.join(map(str, action.choices or ()))})" if listed else ""
        yield f"| {where} | {names} | {cell(help_text + choices + shown)} |"
    for name, sub in subs:
        yield from rows(sub, f"`{name}`")


def table(command: str) -> str:
    """The Markdown table of ``command``'s flags: the sub-command, the flag, what it does."""
    head = ["| command | flag | what it does |", "|---|---|---|"]
    return "\n".join(head + list(rows(command_parser(command), f"`{command}`")))


def updated(text: str) -> str:
    """``text`` with every command's table between its markers replaced by :func:`table`
    (a command without markers is left out)."""
    for command in COMMANDS:
        begin, end = markers(command)
        if begin not in text:
            continue
        head, _, rest = text.partition(begin)
        _, _, tail = rest.partition(end)
        text = f"{head}{begin}\n{table(command)}\n{end}{tail}"
    return text


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if args[:1] == ["--write"]:
        doc = Path(args[1]) if len(args) > 1 else DOC
        tmp = doc.with_suffix(".md.partial")
        tmp.write_text(updated(doc.read_text(encoding="utf-8")), encoding="utf-8")
        tmp.replace(doc)
    elif args:
        print("usage: python -m verify.workflows.cli_reference [--write [DOC]]",
              file=sys.stderr)
        return 2
    else:
        print("\n\n".join(f"{c}\n\n{table(c)}" for c in COMMANDS))
    return 0


if __name__ == "__main__":
    sys.exit(main())
