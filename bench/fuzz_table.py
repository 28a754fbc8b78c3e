"""What ``make fuzz`` counts of each case (:func:`judge`) and its table (:func:`table`);
the criteria are :mod:`bench.fuzz`'s docstring."""

from __future__ import annotations

import json
from collections import Counter
from typing import Any

Result = dict[str, Any]
#: the table's fault columns, in order (a case with any of them is listed as a fault)
FAULTS = ("traceback", "timeout", "crashed", "bad-code", "lines", "no-file", "no-json",
          "silent", "changed")
#: what a replay's outcome is (a silent frame mutation that changes it is ``changed``)
OUTCOME = ("tracked_steps", "final_error_px_tracked", "d_hist", "first_loss")


def replay_json(stdout: str) -> dict[str, Any] | None:
    """The JSON object on the last line of ``stdout``, or None."""
    lines = stdout.strip().splitlines()
    try:
        got = json.loads(lines[-1]) if lines else None
    except ValueError:
        return None
    return got if isinstance(got, dict) else None


def signs(js: dict[str, Any] | None, folder: str) -> set[str]:
    """What a run said about damage: its notes (the case's folder written ``{dir}``),
    events and decode failures."""
    if js is None:
        return set()
    out = {f"note: {n}".replace(folder, "{dir}") for n in js.get("notes") or ()}
    out |= {f"event: {k}" for k in (js.get("events") or {})}
    if js.get("decode_failures"):
        out.add("decode failures")
    return out


def outcome(js: dict[str, Any] | None) -> str:
    """The :data:`OUTCOME` figures of a replay's JSON object, as text."""
    return json.dumps([None if js is None else js.get(k) for k in OUTCOME])


def judge(res: Result, baseline: dict[str, tuple[set[str], str]],
          codes: dict[str, tuple[int, ...]]) -> set[str]:
    """The faults of one case (names of :data:`FAULTS`); ``baseline``: the :func:`signs`
    and :func:`outcome` of each kind's intact seed, ``codes``: each command's documented
    exit codes."""
    if "lost" in res:
        return {str(res["lost"])}
    out: set[str] = set()
    for cmd in ("replay", "audit"):
        r = res[cmd]
        if r["traceback"]:
            out.add("traceback")
        if r["rc"] not in codes[cmd]:
            out.add("bad-code")
        lines = [x for x in r["stderr"].splitlines() if x.strip()]
        if r["rc"] >= 2 and len(lines) != 1:  # an error (1 is a verdict, on stdout)
            out.add("lines")
        if r["rc"] >= 2 and lines and res["where"] not in lines[-1]:
            out.add("no-file")
    js = replay_json(res["replay"]["stdout"])
    if js is None:
        out.add("no-json")
    signs0, outcome0 = baseline[res["kind"]]
    if res["frames_hit"] and res["replay"]["rc"] == 0 and not signs(js, res["where"]) - signs0:
        out.add("silent")
        if outcome(js) != outcome0:
            out.add("changed")
    return out


def table(results: list[Result], faults: list[set[str]], kinds: tuple[str, ...],
          wall_s: float) -> str:
    """The table: per seed kind, the files, each command's exit codes, the faults."""
    head = ["kind", "files", "replay 0", "2", "3", "audit 0", "1", "2", "frames hit",
            *FAULTS]
    rows = []
    for kind in (*kinds, "total"):
        sel = [(r, f) for r, f in zip(results, faults, strict=True)
               if kind in ("total", r["kind"])]
        rc = {c: Counter(r[c]["rc"] for r, _ in sel if c in r) for c in ("replay", "audit")}
        fc = Counter(x for _, f in sel for x in f)
        hit0 = sum(1 for r, _ in sel if r.get("frames_hit") and r["replay"]["rc"] == 0)
        rows.append([kind, len(sel), rc["replay"][0], rc["replay"][2], rc["replay"][3],
                     rc["audit"][0], rc["audit"][1], rc["audit"][2], hit0,
                     *(fc[x] for x in FAULTS)])
    widths = [max(len(str(x)) for x in col) for col in zip(head, *rows, strict=True)]
    fmt = "  ".join(f"{{:{'<' if i == 0 else '>'}{w}}}" for i, w in enumerate(widths))
    lines = [fmt.format(*head), *(fmt.format(*r) for r in rows)]
    n = len(results)
    lines.append(f"{n} files, 2 commands each, wall {wall_s:.1f} s "
                 f"({1e3 * wall_s / max(n, 1):.1f} ms a file); 'frames hit': exit-0 replays "
                 "of a file whose JPEG/PNG frame bytes were mutated, 'silent' of those "
                 "without a new note, event or decode failure, 'changed' of those with "
                 f"another outcome than the intact seed's ({', '.join(OUTCOME)})")
    return "\n".join(lines)


def rc_codes(res: Result) -> str:
    """The case's exit codes, ``replay R, audit A`` (or why there are none)."""
    if "lost" in res:
        return str(res["lost"])
    return f"replay {res['replay']['rc']}, audit {res['audit']['rc']}"

