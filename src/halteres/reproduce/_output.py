"""What a reproduced experiment writes: its tables as CSV and Markdown, its figures as PNG, and one
HTML page (``DIR/<name>/index.html``) with every number beside the thesis's and the notes on where
and why they differ; and the ``index.html`` of ``reproduce all``."""

from __future__ import annotations

import csv
import html
import io
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..io._common import atomic_write
from ..report.html import Figure, Section, Table, render_page

__all__ = ["Experiment", "ResultTable", "agrees", "fmt_ms", "write_experiment", "write_index"]


@dataclass(frozen=True)
class ResultTable:
    """A table: ``rows`` formatted for reading; ``records`` the raw numbers for the CSV."""

    key: str
    title: str
    columns: tuple[str, ...]
    rows: list[tuple[str, ...]]
    records: list[dict[str, Any]]


@dataclass
class Experiment:
    """One reproduced experiment (a thesis table or figure) and what was found."""

    name: str
    title: str
    tables: list[ResultTable] = field(default_factory=list)
    figures: list[Figure] = field(default_factory=list)
    findings: list[str] = field(default_factory=list)  # the checks the issue asks, each with its verdict
    differences: list[str] = field(default_factory=list)  # where ours differ from the thesis, and why
    inputs: list[str] = field(default_factory=list)  # numbers the model was tuned to: inputs, not results
    seconds: float = 0.0  # wall time of its runs, summed over workers
    cpu_seconds: float = 0.0  # CPU time of its runs (what a free core would take)
    runs: int = 0


def fmt_ms(mean: float, std: float, digits: int = 2) -> str:
    """``mean ± std`` as the thesis prints it."""
    if not (math.isfinite(mean) and math.isfinite(std)):
        return "nan"
    return f"{mean:.{digits}f} ± {std:.{digits}f}"


def agrees(ours: float, thesis: float, *, factor: float = 2.0, near: float = 0.3) -> bool:
    """The issue's test: within ``factor`` of the thesis's value, or within ``near`` of it."""
    if not math.isfinite(ours):
        return False
    if abs(ours - thesis) <= near:
        return True
    return thesis != 0 and ours / thesis > 0 and 1 / factor <= ours / thesis <= factor


def _write_text(path: Path, text: str) -> Path:
    def write(tmp: Path) -> None:
        tmp.write_text(text, encoding="utf-8")

    return atomic_write(path, write)


def _markdown(t: ResultTable) -> str:
    head = " | ".join(c.replace("|", "\\|") for c in t.columns)
    lines = [f"**{t.title}**", "", f"| {head} |", "|" + "---|" * len(t.columns)]
    lines += ["| " + " | ".join(c.replace("|", "\\|") for c in r) + " |" for r in t.rows]
    return "\n".join(lines) + "\n"


def _csv(t: ResultTable) -> str:
    buf = io.StringIO()
    keys = list(t.records[0]) if t.records else []
    w = csv.DictWriter(buf, fieldnames=keys, lineterminator="\n")
    w.writeheader()
    for rec in t.records:
        w.writerow({k: ("" if isinstance(v, float) and not math.isfinite(v) else v) for k, v in rec.items()})
    return buf.getvalue()


def write_experiment(exp: Experiment, out_dir: Path) -> Path:
    """Write ``out_dir/<name>/``: ``<table>.csv``, ``<table>.md``, ``<figure>.png``, ``index.html``
    and ``summary.json``; returns the page's path."""
    d = out_dir / exp.name
    d.mkdir(parents=True, exist_ok=True)
    md = [f"# {exp.title}", ""]
    for t in exp.tables:
        _write_text(d / f"{t.key}.csv", _csv(t))
        _write_text(d / f"{t.key}.md", _markdown(t))
        md.append(_markdown(t))
    for f in exp.figures:
        png = f.png

        def write_png(tmp: Path, data: bytes = png) -> None:
            tmp.write_bytes(data)

        atomic_write(d / f"{f.key}.png", write_png)
    for head, items in (("Findings", exp.findings), ("Where ours differ", exp.differences), ("Inputs", exp.inputs)):
        if items:
            md += [f"## {head}", "", *[f"- {x}" for x in items], ""]
    _write_text(d / "README.md", "\n".join(md))
    sections = [
        Section(
            "Tables",
            paragraphs=(f"{exp.runs} simulated runs, {exp.cpu_seconds:.0f} s of CPU ({exp.seconds:.0f} s wall).",),
            tables=tuple(Table(t.columns, t.rows, caption=t.title) for t in exp.tables),
        ),
        Section("Findings", paragraphs=tuple(exp.findings)),
    ]
    if exp.differences:
        sections.append(Section("Where ours differ from the thesis, and why", notes=tuple(exp.differences)))
    if exp.inputs:
        sections.append(Section("Inputs (numbers the model was set to, not results)", paragraphs=tuple(exp.inputs)))
    if exp.figures:
        sections.append(Section("Figures", figures=tuple(exp.figures)))
    page = render_page(exp.title, sections, subtitle=f"halteres reproduce {exp.name}")
    summary = {
        "name": exp.name,
        "title": exp.title,
        "runs": exp.runs,
        "seconds": exp.seconds,
        "cpu_seconds": exp.cpu_seconds,
        "findings": exp.findings,
        "differences": exp.differences,
        "tables": {t.key: t.records for t in exp.tables},
    }
    _write_text(d / "summary.json", json.dumps(summary, indent=1, default=_json_default))
    return _write_text(d / "index.html", page)


def _json_default(v: Any) -> Any:
    return float(v) if hasattr(v, "__float__") else str(v)


def write_index(
    exps: list[Experiment], out_dir: Path, *, seconds: float, cpu_seconds: float | None = None, runs: int | None = None
) -> Path:
    """``out_dir/index.html``: one line per experiment, linking its page, with its findings;
    ``seconds`` the call's wall time, ``cpu_seconds`` and ``runs`` those of every run once (experiments
    that share a run each count it on their own line)."""
    rows = []
    for e in exps:
        link = f'<a href="{html.escape(e.name)}/index.html">{html.escape(e.title)}</a>'
        rows.append(
            f"<tr><td>{link}</td><td>{e.runs}</td><td>{e.cpu_seconds:.0f} s</td>"
            f"<td>{'<br>'.join(html.escape(x) for x in e.findings)}</td></tr>"
        )
    body = (
        "<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'><title>halteres reproduce all</title>"
        "<style>body{font-family:system-ui,sans-serif;max-width:70rem;margin:1.5rem auto;padding:0 1rem}"
        "table{border-collapse:collapse}td,th{border:1px solid #ccc;padding:.2rem .5rem;vertical-align:top}</style>"
        "</head><body><h1>The thesis reproduced in simulation</h1>"
        f"<p>{len(exps)} experiments, {seconds:.0f} s wall time in this call (a resumed call skips the kept runs)"
        + (
            ""
            if cpu_seconds is None
            else f"; {runs} runs, {cpu_seconds:.0f} s of CPU in them, each shared run counted once"
        )
        + ". Every number beside the thesis's on each page.</p>"
        "<table><thead><tr><th>experiment</th><th>runs</th><th>CPU time</th><th>findings</th></tr></thead><tbody>"
        + "".join(rows)
        + "</tbody></table></body></html>"
    )
    return _write_text(out_dir / "index.html", body)
