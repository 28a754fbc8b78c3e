"""The registries table of ``docs/architecture.md``, made from the registries themselves:
``python -m verify.workflows.registries`` prints it, ``--write`` puts it in the document
between its ``registries:begin``/``registries:end`` markers (a test holds the two equal).

Only what stibvs itself registers is listed (built-ins and the ``stibvs`` package's own
entry points), not the plugins that happen to be installed.
"""

from __future__ import annotations

import sys
from pathlib import Path

from replay.plants.registry import PLANTS
from replay.policy import POLICIES
from replay.registry import RegistryView
from replay.runs.inputs import READERS
from replay.tracker import TRACKERS
from verify.audits.registry import AUDITS

DOC = Path(__file__).resolve().parents[2] / "docs" / "architecture.md"
BEGIN, END = "<!-- registries:begin -->", "<!-- registries:end -->"



#: kind -> (the registry, its interface, where the registry is)
KINDS: tuple[tuple[RegistryView, str, str], ...] = (
    (POLICIES, "`Policy` / `PolicyFactory`", "`replay/policy.py`"),
    (TRACKERS, "`Tracker` / `TrackerFactory`", "`replay/tracker.py`"),
    (PLANTS, "`Plant` / `PlantFactory`", "`replay/plants/registry.py`"),
    (READERS, "`Input` / `InputFormat`", "`replay/runs/inputs.py`"),
    (AUDITS, "`Audit`", "`verify/audits/registry.py`"),
)


def ours(source: str) -> bool:
    """Registered by stibvs itself: a built-in, or an entry point of our own packages."""
    return source == "built-in" or source.split(" ")[-1].split(".")[0] in (
        "replay", "verify", "sim_recorder")


def table() -> str:
    """Two Markdown tables: the kinds (group, interface, registry), then every name."""
    lines = ["| kind | entry-point group | interface | registry |", "|---|---|---|---|"]
    lines += [f"| {reg.kind} | `{reg.group}` | {interface} | {where} |"
              for reg, interface, where in KINDS]
    lines += ["", "| kind | name | what it is |", "|---|---|---|"]
    for reg, _, _ in KINDS:
        for x in reg.listing():
            if not ours(x.source):
                continue
            what = x.description if x.source == "built-in" else reg.entry(x.name).description
            lines.append(f"| {reg.kind} | `{x.name}` | {what} |")
    return "\n".join(lines)


def updated(text: str) -> str:
    """``text`` with the table between the markers replaced by :func:`table`."""
    head, _, rest = text.partition(BEGIN)
    _, _, tail = rest.partition(END)
    return f"{head}{BEGIN}\n{table()}\n{END}{tail}"


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if args == ["--write"]:
        DOC.write_text(updated(DOC.read_text(encoding="utf-8")), encoding="utf-8")
    else:
        print(table())
    return 0


if __name__ == "__main__":
    sys.exit(main())
