"""The flag tables of ``docs/cli.md``, made from the commands' own argument parsers:
``python -m verify.workflows.cli_reference`` prints them, ``--write [DOC]`` puts each one in
the document between its ``<!-- flags:COMMAND:begin -->``/``<!-- flags:COMMAND:end -->``
markers (a test holds the document equal to the parsers).

It lives in the workflows because it is the one place that sees all four commands.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Iterator
from pathlib import Path

from replay.cli.main import parser as replay_parser
from replay.cli.scenario import parser as scenario_parser
from sim_recorder.cli import parser as record_parser
from verify.cli import parser as verify_parser

DOC = Path("docs") / "cli.md"
#: command -> its parser (the function its console script builds it with)
COMMANDS: dict[str, Callable[[], argparse.ArgumentParser]] = {
    "stibvs-record": record_parser,
    "stibvs-replay": replay_parser,
    "stibvs-verify": verify_parser,
    "stibvs-scenario": scenario_parser,
}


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
    return "\n".join(head + list(rows(COMMANDS[command](), f"`{command}`")))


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
