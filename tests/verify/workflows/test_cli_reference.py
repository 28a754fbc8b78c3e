"""docs/cli.md's flag tables are the parsers' own (made by
``python -m verify.workflows.cli_reference --write``)."""

from __future__ import annotations

from pathlib import Path

from verify.workflows.cli_reference import COMMANDS, markers, table, updated

DOC = Path(__file__).resolve().parents[3] / "docs" / "cli.md"


def test_the_flag_tables_read_the_parsers() -> None:
    text = DOC.read_text(encoding="utf-8")
    for command in COMMANDS:
        begin, end = markers(command)
        assert begin in text and end in text, command
    assert updated(text) == text, "run: python -m verify.workflows.cli_reference --write"


def test_a_table_lists_sub_commands_and_flags() -> None:
    t = table("stibvs-verify")
    assert "| `audit` | `--only` |" in t and "| `gate` |" in t
    assert "`--help`" not in t
