"""The generated parts of a docs page: the text between a start marker and the end marker, rewritten (tools only;
standard library only, so that a tool reading the package with ``ast`` imports nothing of it)."""

from __future__ import annotations

from pathlib import Path

#: the line that ends every generated part
END = "<!-- end of generated part -->"


def replace_part(doc: Path, text: str, start: str, body: str) -> str:
    """``text`` (the page ``doc``) with the part after the ``start`` marker, up to :data:`END`, replaced by ``body``."""
    if start not in text:
        raise SystemExit(f"{doc}: no '{start}' marker; add it where the generated part goes")
    a = text.index(start) + len(start)
    b = text.find(END, a)
    if b < 0:
        raise SystemExit(f"{doc}: no '{END}' after '{start}'")
    return text[:a] + "\n" + body + text[b:]


def write_page(doc: Path, text: str) -> None:
    """``doc`` rewritten with ``text`` (through a temporary file beside it, renamed over it)."""
    tmp = doc.with_suffix(".md.tmp")
    tmp.write_text(text)
    tmp.replace(doc)
