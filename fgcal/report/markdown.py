"""report.md: the comparison as Markdown (figures linked from ``figures/``, tables inline)."""

from __future__ import annotations

from fgcal.io.markdown import markdown_table as _markdown_table
from fgcal.records.comparison import Comparison, Table
from fgcal.report.tables import SECTIONS, section_items


def markdown_table(table: Table) -> str:
    """One table as GitHub-flavoured Markdown (title, header, rows, note)."""
    return _markdown_table(table.columns, table.rows, table.title, table.note)


def render_markdown(comp: Comparison, figures: list, tables: list[Table], data_files: list[str],
                    sections: list[tuple[str, list[str]]] | None = None) -> str:
    """The whole report.md; ``figures`` are :class:`~fgcal.report.figures.FigureFile` (paths under figures/);
    ``sections`` default to :data:`~fgcal.report.tables.SECTIONS`."""
    figs = {f.key: f for f in figures}
    tabs = {t.key: t for t in tables}
    out = [f"# {comp.title}", ""]
    if comp.info.get("dataset"):
        out += [f"Dataset: `{comp.info['dataset']}`", ""]
    out += [f"Methods: {', '.join(comp.methods)}. All converged: **{'yes' if comp.converged else 'no'}**. "
            f"All calibrated (converged and identifiable): **{'yes' if comp.calibrated else 'no'}**.", ""]
    out += [f"- **{line}**" for line in comp.verdict_lines()] + ([""] if comp.verdict_lines() else [])
    if comp.notes:
        out += [f"- {n}" for n in comp.notes] + [""]
    for title, items in SECTIONS if sections is None else sections:
        resolved = section_items(items, tabs, figs)
        if not resolved and title != "Repeatability":
            continue
        out += [f"## {title}", ""]
        if not resolved:
            out += ["No configuration has repeated frames; repeatability (the paper's Table 2) is not available.", ""]
        for kind, obj in resolved:
            if kind == "table":
                out += [markdown_table(obj), ""]
            else:
                out += [f"![{obj.title}](figures/{obj.path.name})", "", f"*{obj.caption}*", ""]
            if title == "Verdict" and kind == "table" and obj.key == "verdict":
                out += ["### Next", "", *comp.next_markdown()]
    out += ["## Files", "", "The numbers behind every table and figure:", ""]
    out += [f"- `{name}`" for name in data_files] + [""]
    return "\n".join(out)
