"""docs/architecture.md's registries table is the registries' own (made by
``python -m verify.workflows.registries --write``)."""

from __future__ import annotations

from verify.workflows.registries import BEGIN, DOC, END, table, updated


def test_the_architecture_table_reads_the_registries() -> None:
    text = DOC.read_text(encoding="utf-8")
    assert BEGIN in text and END in text
    assert updated(text) == text, "run: python -m verify.workflows.registries --write"
    assert "| policy | `fixed:K` |" in table() and "| reader | `ros1` |" in table()
