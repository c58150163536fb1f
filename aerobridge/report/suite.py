"""The fault suite's results: the table ``aerobridge sim suite`` prints, its JSON and HTML page.
Pure except the writers at the end."""

from __future__ import annotations

import html
import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

COLUMNS = ("scenario", "expected", "got", "time s", "faults", "invariants", "result")


def _faults(c: Mapping[str, Any]) -> str:
    """Faults applied of those the scenario declares ("-": none declared)."""
    f = c.get("faults") or {}
    declared = int(f.get("declared", 0))
    return "-" if declared == 0 else f"{int(f.get('fired', 0))}/{declared}"


def _unfired(c: Mapping[str, Any]) -> bool:
    f = c.get("faults") or {}
    return int(f.get("fired", 0)) < int(f.get("declared", 0))


def rows(cases: Sequence[Mapping[str, Any]]) -> list[tuple[str, ...]]:
    out: list[tuple[str, ...]] = []
    for c in cases:
        if c.get("skipped"):
            out.append((c["name"], "|".join(c["expected"]), "-", "-", "-", "-", "skipped"))
            continue
        failed = [k["name"] for k in c.get("checks", []) if not k["held"]]
        held = "all held" if not failed else "FAILED: " + ", ".join(failed)
        wall = c.get("wall_s")
        out.append(
            (
                c["name"],
                "|".join(c["expected"]),
                str(c.get("got")),
                "-" if wall is None else f"{float(wall):.0f}",
                _faults(c),
                held,
                "pass" if c.get("passed") else "FAIL",
            )
        )
    return out


def table(cases: Sequence[Mapping[str, Any]], title: str = "") -> str:
    body = rows(cases)
    widths = [
        max(len(h), *(len(r[i]) for r in body)) if body else len(h) for i, h in enumerate(COLUMNS)
    ]
    fmt = "  ".join(f"{{:<{w}}}" for w in widths)
    lines = [title] if title else []
    lines += [fmt.format(*COLUMNS), fmt.format(*("-" * w for w in widths))]
    lines += [fmt.format(*r) for r in body]
    lines.append(totals_line(cases))
    return "\n".join(lines)


def totals(cases: Sequence[Mapping[str, Any]]) -> dict[str, int]:
    ran = [c for c in cases if not c.get("skipped")]
    return {
        "scenarios": len(cases),
        "ran": len(ran),
        "skipped": len(cases) - len(ran),
        "passed": sum(1 for c in ran if c.get("passed")),
        "as_expected": sum(1 for c in ran if c.get("as_expected")),
        "invariants_held": sum(1 for c in ran if c.get("invariants_held")),
        "faults_unfired": sum(1 for c in ran if _unfired(c)),
    }


def totals_line(cases: Sequence[Mapping[str, Any]]) -> str:
    t = totals(cases)
    return (
        f"{t['passed']} of {t['ran']} passed ({t['as_expected']} as expected, "
        f"{t['invariants_held']} with every invariant held), {t['skipped']} skipped"
        + (
            f"; {t['faults_unfired']} never reached a fault they declare (not tested by it)"
            if t["faults_unfired"]
            else ""
        )
    )


def failures(cases: Sequence[Mapping[str, Any]]) -> str:
    """One line per failed invariant or unexpected outcome, with the measured figure."""
    lines = []
    for c in cases:
        if c.get("skipped"):
            lines.append(f"{c['name']}: skipped: {c['skipped']}")
            continue
        if not c.get("as_expected"):
            lines.append(f"{c['name']}: expected {'|'.join(c['expected'])}, got {c.get('got')}")
        for k in c.get("checks", []):
            if not k["held"]:
                lines.append(f"{c['name']}: {k['name']}: {k['detail']}")
    return "\n".join(lines)


def write_json(path: Path, meta: Mapping[str, Any], cases: Sequence[Mapping[str, Any]]) -> None:
    doc = {"suite": dict(meta), "totals": totals(cases), "scenarios": list(cases)}
    path.write_text(json.dumps(doc, indent=2) + "\n", encoding="utf-8")


def write_html(path: Path, meta: Mapping[str, Any], cases: Sequence[Mapping[str, Any]]) -> None:
    head = "".join(f"<th>{html.escape(h)}</th>" for h in COLUMNS)
    body = []
    for c, r in zip(cases, rows(cases), strict=True):
        colour = {"pass": "#dfd", "FAIL": "#fdd"}.get(r[-1], "#eee")
        cells = "".join(f"<td>{html.escape(x)}</td>" for x in r)
        checks = "<br>".join(
            html.escape(f"{'ok' if k['held'] else 'FAILED'} {k['name']}: {k['detail']}")
            for k in c.get("checks", [])
        )
        body.append(
            f"<tr style='background:{colour}'>{cells}</tr>"
            f"<tr><td colspan='{len(COLUMNS)}' style='font-size:small'>{checks or html.escape(str(c.get('skipped') or ''))}</td></tr>"
        )
    page = [
        "<!doctype html><html><head><meta charset='utf-8'><title>AeroBridge fault suite</title>",
        "<style>body{font-family:sans-serif;max-width:1100px;margin:auto}td,th{padding:3px 8px;"
        "text-align:left}pre{background:#f6f6f6;padding:8px}</style></head><body>",
        "<h1>AeroBridge fault suite</h1>",
        f"<pre>{html.escape(json.dumps(dict(meta), indent=1))}</pre>",
        f"<p>{html.escape(totals_line(cases))}</p>",
        f"<table><tr>{head}</tr>{''.join(body)}</table></body></html>",
    ]
    path.write_text("\n".join(page), encoding="utf-8")
