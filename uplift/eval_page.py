"""The pictures ``uplift evaluate`` writes beside its ``<out>.json`` and ``<out>.md``:
``<out>.png`` (``figures.evaluation_figure``) and ``<out>.html``, a page that shows the
figure and the Markdown report's tables (the same text, as HTML), with a relative link
to the PNG so the three files can be copied together."""

from __future__ import annotations

import html
from pathlib import Path
from typing import Any
from urllib.parse import quote

from mocap_pipeline.files import write_atomic

from .experiment_figures import write_experiment_figures
from .figures import write_evaluation_figure

_CSS = """
body { font-family: sans-serif; margin: 1.5em auto; max-width: 1300px; color: #222; }
table { border-collapse: collapse; margin: 0.5em 0 1em; }
th, td { border: 1px solid #ccc; padding: 0.2em 0.5em; text-align: right; }
th:first-child, td:first-child { text-align: left; }
figure img { max-width: 100%; border: 1px solid #ddd; }
"""


def _cells(line: str) -> list[str]:
    return [c.strip() for c in line.strip().strip("|").split("|")]


def markdown_to_html(text: str) -> str:
    """The HTML of a Markdown report as ``uplift.report.markdown_report`` writes it: ``#``
    headings, paragraphs, and pipe tables (first row the header, the ``|---|`` rule
    dropped; tables numbered ``table-1``, ``table-2``, ...). Text is escaped."""
    parts: list[str] = []
    table: list[list[str]] = []

    def close_table() -> None:
        if not table:
            return
        head = "".join(f"<th>{html.escape(c)}</th>" for c in table[0])
        body = "\n".join("<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in row)
                         + "</tr>" for row in table[1:])
        parts.append(f'<table id="table-{sum(p.startswith("<table") for p in parts) + 1}">'
                     f"\n<tr>{head}</tr>\n{body}\n</table>")
        table.clear()

    for line in text.splitlines():
        stripped = line.strip()
        if stripped.startswith("|"):
            if not set(stripped) <= set("|-: "):
                table.append(_cells(stripped))
            continue
        close_table()
        if stripped.startswith("#"):
            level = min(len(stripped) - len(stripped.lstrip("#")), 6)
            parts.append(f"<h{level}>{html.escape(stripped.lstrip('#').strip())}</h{level}>")
        elif stripped:
            parts.append(f"<p>{html.escape(stripped)}</p>")
    close_table()
    return "\n".join(parts)


def write_evaluation_page(report: dict[str, Any], markdown: str, out: str | Path,
                          title: str = "Evaluation") -> tuple[Path, Path]:
    """Write ``<out>.png`` and ``<out>.html`` (`out` without suffix, as ``write_report``),
    and the figures of the report's experiment entries (``<out>_adaptive.png`` ...:
    ``uplift.experiment_figures``); returns the first two paths. Raises VizMissing
    without matplotlib.

    Parameters
    ----------
    report : the ``evaluate_sequences`` report (with checkpoint, corpus, split)
    markdown : its Markdown (``markdown_report``), shown below the figure
    out : Path, the report path without suffix
    title : the page and figure title
    """
    out = Path(out)
    png = write_evaluation_figure(report, out.with_suffix(".png"), title)
    page = out.with_suffix(".html")
    body = (f'<figure id="evaluation-figure"><img src="{quote(png.name)}" '
            f'alt="scores per s_in and per action"><figcaption>{html.escape(title)}: '
            "scores per key-frame stride s_in, all frames against key-frames only, and per "
            "action or sequence (mm, lower is better)</figcaption></figure>\n"
            + "".join(f'<figure><img src="{quote(p.name)}" alt="{html.escape(c)}">'
                      f"<figcaption>{html.escape(c)}</figcaption></figure>\n"
                      for p, c in write_experiment_figures(report, out))
            + markdown_to_html(markdown))
    text = ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            f"<title>{html.escape(title)}</title><style>{_CSS}</style></head>\n<body>\n"
            f"{body}\n</body></html>\n")
    write_atomic(page, lambda tmp: tmp.write_text(text, encoding="utf-8"))
    return png, page
