"""docs/architecture.md's registries table is the registries' own (made by
``python -m verify.workflows.registries --write``)."""

from __future__ import annotations

from pathlib import Path

from verify.workflows.registries import BEGIN, DOC, END, main, table, updated

ROOT = Path(__file__).resolve().parents[3]


def test_the_architecture_table_reads_the_registries() -> None:
    text = (ROOT / DOC).read_text(encoding="utf-8")
    assert BEGIN in text and END in text
    assert updated(text) == text, "run: python -m verify.workflows.registries --write"
    assert "| policy | `fixed:K` |" in table() and "| reader | `ros1` |" in table()


def test_write_puts_the_table_into_the_named_document(tmp_path: Path) -> None:
    doc = tmp_path / "arch.md"
    doc.write_text(f"# head\n{BEGIN}\nold\n{END}\ntail\n", encoding="utf-8")
    assert main(["--write", str(doc)]) == 0
    assert doc.read_text(encoding="utf-8") == f"# head\n{BEGIN}\n{table()}\n{END}\ntail\n"
    assert main(["--write", str(tmp_path / "none.md")]) == 2
