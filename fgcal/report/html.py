"""report.html: the comparison as one self-contained page (figures embedded as base64 PNG, inline CSS)."""

from __future__ import annotations

import base64
import html
import math
from pathlib import Path

from fgcal.io.markdown import format_cell
from fgcal.records.comparison import Comparison, Table
from fgcal.report.tables import SECTIONS, section_items

_CSS = """
body { font-family: -apple-system, "Segoe UI", Roboto, "DejaVu Sans", sans-serif; margin: 0; color: #222;
       background: #f6f7f9; }
header { background: #23303d; color: #fff; padding: 18px 32px; }
header h1 { margin: 0 0 4px 0; font-size: 22px; }
header p { margin: 2px 0; color: #c9d3dc; font-size: 13px; }
nav { background: #fff; border-bottom: 1px solid #ddd; padding: 8px 32px; font-size: 13px; }
nav a { margin-right: 14px; color: #23507a; text-decoration: none; }
main { max-width: 1180px; margin: 0 auto; padding: 8px 32px 40px 32px; }
section { background: #fff; border: 1px solid #e1e4e8; border-radius: 6px; margin: 18px 0; padding: 6px 20px 16px; }
h2 { font-size: 18px; border-bottom: 1px solid #eee; padding-bottom: 6px; }
h3 { font-size: 14px; margin: 18px 0 6px; }
table { border-collapse: collapse; font-size: 12.5px; margin: 4px 0; }
th, td { padding: 3px 9px; border-bottom: 1px solid #eceef1; white-space: nowrap; }
th { background: #f0f2f5; text-align: left; font-weight: 600; white-space: normal; vertical-align: bottom;
     min-width: 60px; }
td.num { text-align: right; font-variant-numeric: tabular-nums; }
td.text { white-space: normal; max-width: 460px; }
.scroll { overflow-x: auto; max-height: 520px; overflow-y: auto; }
figure { margin: 12px 0; }
figure img { max-width: 100%; height: auto; border: 1px solid #eee; }
figcaption, .note { font-size: 12px; color: #555; margin-top: 4px; }
.notes { background: #fff8e1; border: 1px solid #f1dfa4; border-radius: 6px; padding: 8px 16px; font-size: 13px; }
.badge { display: inline-block; padding: 1px 8px; border-radius: 9px; font-size: 12px; color: #fff; }
.ok { background: #2e7d32; } .bad { background: #c62828; }
.dot { display: inline-block; width: 9px; height: 9px; border-radius: 5px; margin-right: 5px; }
.kpi { display: flex; gap: 14px; flex-wrap: wrap; margin: 10px 0; }
.kpi div { border: 1px solid #e1e4e8; border-radius: 6px; padding: 8px 14px; min-width: 170px; }
.kpi b { display: block; font-size: 20px; }
.kpi span { font-size: 12px; color: #555; }
"""

_DOT = {"staged (paper)": "#d95f02", "joint graph": "#1b9e77", "nominal model": "#8c8c8c"}


def _cell(v: object, first: bool) -> str:
    text = format_cell(v)
    if first and text in _DOT:
        return f'<td><span class="dot" style="background:{_DOT[text]}"></span>{html.escape(text)}</td>'
    is_num = isinstance(v, int | float) and not isinstance(v, bool) or text.startswith("±") or text == "—"
    cls = "num" if is_num else ("text" if len(text) > 40 else "")
    return f'<td class="{cls}">{html.escape(text)}</td>' if cls else f"<td>{html.escape(text)}</td>"


def html_table(table: Table) -> str:
    """One table as an HTML fragment (title, table, note)."""
    head = "".join(f"<th>{html.escape(c)}</th>" for c in table.columns)
    body = "".join("<tr>" + "".join(_cell(v, k == 0) for k, v in enumerate(row)) + "</tr>" for row in table.rows)
    note = f'<p class="note">{html.escape(table.note)}</p>' if table.note else ""
    return (f'<h3 id="table-{table.key}">{html.escape(table.title)}</h3><div class="scroll"><table '
            f'data-table="{table.key}"><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table></div>{note}')


def _figure(fig) -> str:
    data = base64.b64encode(Path(fig.path).read_bytes()).decode("ascii")
    return (f'<figure id="figure-{fig.key}"><img alt="{html.escape(fig.title)}" data-figure="{fig.key}" '
            f'src="data:image/png;base64,{data}"><figcaption><b>{html.escape(fig.title)}.</b> '
            f"{html.escape(fig.caption)}</figcaption></figure>")


def _kpis(comp: Comparison) -> str:
    ref = comp.accuracy_reference
    cards = []
    for m, r in comp.runs.items():
        name = {"staged": "staged (paper)", "graph": "joint graph"}.get(m, m)
        s = r.accuracy.get(ref) if ref else None
        if s and math.isfinite(s.get("position_mean_mm", math.nan)):
            cards.append(f'<div><span><span class="dot" style="background:{_DOT.get(name, "#888")}"></span>'
                         f"{html.escape(name)}: ΔP / ΔR vs. {html.escape(ref)}</span><b>"
                         f"{s['position_mean_mm']:.3g} mm / {s['orientation_mean_deg']:.3g}°</b></div>")
    return f'<div class="kpi">{"".join(cards)}</div>' if cards else ""


def _next_html(comp: Comparison) -> str:
    """The next steps of each method: what to fix (numbered), then the commands (a code block)."""
    parts = ["<h3>Next</h3>"]
    for m, steps in comp.next_steps().items():
        if len(comp.runs) > 1:
            parts.append(f"<p><b>{html.escape(m)}</b> ({'usable' if steps.usable else 'not usable'}):</p>")
        if steps.fixes:
            parts.append("<p>Fix first (the verdict's checks, most likely cause first):</p><ol>"
                         + "".join(f"<li>{html.escape(f)}</li>" for f in steps.fixes) + "</ol><p>then solve again:</p>")
        if steps.commands:
            parts.append("<pre><code>" + html.escape("\n".join(steps.commands)) + "</code></pre>")
    return "".join(parts)


def render_html(comp: Comparison, figures: list, tables: list[Table], data_files: list[str],
                sections: list[tuple[str, list[str]]] | None = None) -> str:
    """The whole report.html (no external resources); ``sections``: the layout (default
    :data:`~fgcal.report.tables.SECTIONS`)."""
    figs = {f.key: f for f in figures}
    tabs = {t.key: t for t in tables}
    ok = '<span class="badge ok">all converged</span>' if comp.converged else \
        '<span class="badge bad">not converged</span>'
    if comp.converged and not comp.calibrated:
        ok = '<span class="badge bad">not identifiable</span>'
    ok += "".join(f'<br><span class="badge bad">{html.escape(line)}</span>' for line in comp.verdict_lines())
    sub = [f"Methods: {html.escape(', '.join(comp.methods))} {ok}"]
    if comp.info.get("dataset"):
        sub.append(f"Dataset: <code>{html.escape(str(comp.info['dataset']))}</code>")
    layout = SECTIONS if sections is None else sections
    sections, nav = [], []
    for k, (title, items) in enumerate(layout):
        resolved = section_items(items, tabs, figs)
        if not resolved and title != "Repeatability":
            continue
        parts = [f'<section id="s{k}"><h2>{html.escape(title)}</h2>']
        if title == "Summary":
            parts.append(_kpis(comp))
        if not resolved:
            parts.append('<p class="note">No configuration has repeated frames; repeatability (the paper\'s '
                         "Table 2) is not available.</p>")
        for kind, obj in resolved:
            parts.append(html_table(obj) if kind == "table" else _figure(obj))
            if title == "Verdict" and kind == "table" and obj.key == "verdict":
                parts.append(_next_html(comp))
        sections.append("".join(parts) + "</section>")
        nav.append(f'<a href="#s{k}">{html.escape(title)}</a>')
    notes = ""
    if comp.notes:
        notes = '<div class="notes"><ul>' + "".join(f"<li>{html.escape(n)}</li>" for n in comp.notes) + \
            "</ul></div>"
    files = "".join(f"<li><code>{html.escape(f)}</code></li>" for f in data_files)
    sections.append(f'<section id="files"><h2>Files</h2><p class="note">The numbers behind every table and figure '
                    f"(next to this file):</p><ul>{files}</ul></section>")
    nav.append('<a href="#files">Files</a>')
    return ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            f"<title>{html.escape(comp.title)}</title><style>{_CSS}</style></head><body>"
            f"<header><h1>{html.escape(comp.title)}</h1>{''.join(f'<p>{s}</p>' for s in sub)}</header>"
            f"<nav>{''.join(nav)}</nav><main>{notes}{''.join(sections)}</main></body></html>\n")


#: the report pages' style sheet and figure block, for other reports of this layer (fgcal.report.history)
CSS = _CSS
figure_html = _figure
