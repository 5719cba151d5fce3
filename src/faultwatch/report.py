"""Self-contained HTML reports: headings, text, tables and figures in one file.

An :class:`HtmlReport` collects blocks and writes a single ``.html`` file that
needs nothing else: figures are embedded as base64 PNG, the style sheet is
inline, there are no scripts and no links to external resources. A table of
contents is built from the headings.

Examples
--------
>>> import pandas as pd
>>> report = HtmlReport("Motor test 3")
>>> _ = report.add_heading("Summary").add_paragraph("No alarm < 2 s & > 5 s.")
>>> _ = report.add_table(pd.DataFrame({"false alarms": [0.0125]}))
>>> html = report.to_html()
>>> "No alarm &lt; 2 s &amp; &gt; 5 s." in html
True

May import: pandas, matplotlib, :mod:`faultwatch.exceptions` and the top-level
package (``__version__``).
"""

from __future__ import annotations

import base64
import html
import io
import re
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import pandas as pd
from matplotlib.figure import Figure

from . import __version__
from .exceptions import DataError

__all__ = ["HtmlReport"]

_CSS = """
:root { --ink: #1d2430; --muted: #5b6472; --line: #d9dee6; --accent: #1f5fa8;
        --band: #f5f7fa; }
* { box-sizing: border-box; }
body { margin: 0; color: var(--ink); background: #fff;
       font: 16px/1.55 system-ui, -apple-system, "Segoe UI", Roboto,
             "Helvetica Neue", Arial, sans-serif; }
main { max-width: 1000px; margin: 0 auto; padding: 2rem 1.5rem 3rem; }
h1 { font-size: 1.9rem; margin: 0 0 0.3rem; line-height: 1.2; }
h2 { font-size: 1.4rem; margin: 2.2rem 0 0.6rem; padding-bottom: 0.25rem;
     border-bottom: 1px solid var(--line); }
h3 { font-size: 1.15rem; margin: 1.6rem 0 0.5rem; }
h4, h5, h6 { font-size: 1rem; margin: 1.2rem 0 0.4rem; }
p { margin: 0.5rem 0 0.9rem; }
.subtitle { color: var(--muted); margin: 0 0 1.5rem; }
nav.toc { background: var(--band); border: 1px solid var(--line);
          border-radius: 6px; padding: 0.8rem 1.2rem; margin: 1rem 0 1.5rem; }
nav.toc h2 { font-size: 1rem; margin: 0 0 0.3rem; border: 0; padding: 0; }
nav.toc ul { margin: 0.2rem 0; padding-left: 1.2rem; }
nav.toc a { color: var(--accent); text-decoration: none; }
nav.toc a:hover { text-decoration: underline; }
figure { margin: 1.2rem 0 1.6rem; }
figure img { display: block; max-width: 100%; height: auto; margin: 0 auto; }
figcaption { color: var(--muted); font-size: 0.92rem; margin-top: 0.4rem;
             text-align: center; }
figure.table figcaption { text-align: left; margin: 0 0 0.4rem; }
.table-scroll { overflow-x: auto; }
table.data { border-collapse: collapse; font-size: 0.92rem;
             font-variant-numeric: tabular-nums; }
table.data th, table.data td { padding: 0.3rem 0.7rem;
                               border-bottom: 1px solid var(--line); }
table.data thead th { border-bottom: 2px solid var(--ink); text-align: left;
                      vertical-align: bottom; }
table.data td { text-align: right; }
table.data tbody th { text-align: left; font-weight: 600; }
table.data tbody tr:nth-child(even) { background: var(--band); }
footer { color: var(--muted); font-size: 0.85rem; margin-top: 3rem;
         border-top: 1px solid var(--line); padding-top: 0.6rem; }
@media print { nav.toc { display: none; } main { max-width: none; } }
""".strip()

_PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@dataclass(frozen=True, slots=True)
class _Heading:
    text: str
    level: int
    anchor: str


def _float_formatter(
    float_format: str | Callable[[float], str],
) -> Callable[[float], str]:
    """Turn ``".4g"``, ``"{:.4g}"`` or a callable into a float formatter."""
    if callable(float_format):
        formatter = float_format
    elif isinstance(float_format, str):
        template = float_format if "{" in float_format else "{:" + float_format + "}"

        def formatter(value: float) -> str:
            return template.format(value)

    else:
        raise TypeError(
            "float_format must be a format spec such as '.4g', a template such "
            f"as '{{:.4g}}', or a callable; got {type(float_format).__name__}."
        )
    try:
        sample = formatter(1.5)
    except (ValueError, TypeError, IndexError, KeyError) as exc:
        raise DataError(
            f"float_format {float_format!r} cannot format a float ({exc}); use a "
            "spec such as '.4g' or '.3f'."
        ) from None
    if not isinstance(sample, str):
        raise TypeError(
            f"float_format must return str; it returned {type(sample).__name__}."
        )
    return formatter


class HtmlReport:
    """A single-file HTML report built block by block.

    Parameters
    ----------
    title : str
        Page title, shown as the top heading (``<h1>``).
    subtitle : str, optional
        A line under the title (e.g. the data file and date).
    table_of_contents : bool
        Whether to put a table of contents, built from the headings, under the
        title (only if there is at least one heading).

    Notes
    -----
    Text given to :meth:`add_heading`, :meth:`add_paragraph` and captions is
    HTML-escaped; :meth:`add_html` inserts trusted markup verbatim. Each
    ``add_*`` method returns the report, so calls can be chained.

    Examples
    --------
    >>> report = HtmlReport("Run 7").add_heading("Detection")
    >>> "#detection" in report.to_html()
    True
    """

    def __init__(
        self,
        title: str,
        *,
        subtitle: str | None = None,
        table_of_contents: bool = True,
    ) -> None:
        if not isinstance(title, str) or not title.strip():
            raise DataError("title must be a non-empty string, e.g. 'Motor test 3'.")
        self.title = title
        self.subtitle = subtitle
        self.table_of_contents = table_of_contents
        self._blocks: list[str | _Heading] = []
        self._anchors: set[str] = set()
        self._n_figures = 0
        self._n_tables = 0

    # ------------------------------------------------------------------ blocks
    def add_heading(self, text: str, level: int = 2) -> HtmlReport:
        """Add a section heading (listed in the table of contents).

        Parameters
        ----------
        text : str
            Heading text (escaped).
        level : int
            2 for a section, 3 for a subsection, up to 6 (1 is the title).

        Returns
        -------
        HtmlReport
            ``self``.
        """
        if isinstance(level, bool) or not isinstance(level, int) or not 2 <= level <= 6:
            raise DataError(
                f"level must be an integer from 2 to 6 (1 is the report title); "
                f"got {level!r}."
            )
        text = str(text)
        self._blocks.append(_Heading(text, level, self._unique_anchor(text)))
        return self

    def add_paragraph(self, text: str) -> HtmlReport:
        """Add a paragraph of plain text (escaped; line breaks kept).

        Parameters
        ----------
        text : str
            The text.

        Returns
        -------
        HtmlReport
            ``self``.
        """
        escaped = html.escape(str(text)).replace("\n", "<br>\n")
        self._blocks.append(f"<p>{escaped}</p>")
        return self

    def add_html(self, raw: str) -> HtmlReport:
        """Insert trusted HTML verbatim (not escaped, not checked).

        Parameters
        ----------
        raw : str
            HTML markup. Keep the report self-contained: no external links.

        Returns
        -------
        HtmlReport
            ``self``.
        """
        if not isinstance(raw, str):
            raise TypeError(f"raw must be str; got {type(raw).__name__}.")
        self._blocks.append(raw)
        return self

    def add_table(
        self,
        dataframe: pd.DataFrame | pd.Series,
        *,
        caption: str | None = None,
        float_format: str | Callable[[float], str] = ".4g",
        index: bool = True,
    ) -> HtmlReport:
        """Add a table (cells escaped), numbered "Table 1", "Table 2", ...

        Parameters
        ----------
        dataframe : DataFrame or Series
            The table; a Series becomes one column.
        caption : str, optional
            Caption shown above the table (escaped).
        float_format : str or callable
            Format of float cells: a spec (``".4g"``), a template
            (``"{:.2%}"``) or a function of one float returning str.
        index : bool
            Whether to show the index as the first column.

        Returns
        -------
        HtmlReport
            ``self``.

        Raises
        ------
        TypeError
            If ``dataframe`` is not a DataFrame or Series, or ``float_format``
            is of the wrong kind.
        DataError
            If ``float_format`` cannot format a float.
        """
        if isinstance(dataframe, pd.Series):
            dataframe = dataframe.to_frame()
        if not isinstance(dataframe, pd.DataFrame):
            raise TypeError(
                "dataframe must be a pandas DataFrame or Series; got "
                f"{type(dataframe).__name__}. Wrap arrays in pd.DataFrame(...)."
            )
        formatter = _float_formatter(float_format)
        table = dataframe.to_html(
            float_format=formatter,
            border=0,
            classes="data",
            escape=True,
            index=index,
            na_rep="-",
        )
        self._n_tables += 1
        label = f"Table {self._n_tables}."
        caption_html = (
            f"<figcaption><strong>{label}</strong> {html.escape(caption)}</figcaption>"
            if caption
            else ""
        )
        self._blocks.append(
            f'<figure class="table">{caption_html}\n'
            f'<div class="table-scroll">\n{table}\n</div></figure>'
        )
        return self

    def add_figure(
        self,
        fig: Figure,
        *,
        caption: str | None = None,
        png_path: str | Path | None = None,
        dpi: int = 110,
        close: bool = True,
    ) -> HtmlReport:
        """Embed a matplotlib figure as a base64 PNG, numbered "Figure 1", ...

        Parameters
        ----------
        fig : matplotlib.figure.Figure
            The figure, e.g. from :mod:`faultwatch.plotting`.
        caption : str, optional
            Caption shown under the figure (escaped); also the image's alt text.
        png_path : str or Path, optional
            Also save the same PNG there (parent folders are created).
        dpi : int
            Resolution of the PNG.
        close : bool
            Close the figure afterwards (frees its memory when pyplot manages
            it; figures from :mod:`faultwatch.plotting` are not in pyplot's
            registry and are simply released).

        Returns
        -------
        HtmlReport
            ``self``.

        Raises
        ------
        TypeError
            If ``fig`` is not a matplotlib Figure.
        """
        if not isinstance(fig, Figure):
            raise TypeError(
                f"fig must be a matplotlib Figure; got {type(fig).__name__}. "
                "For an Axes pass ax.figure."
            )
        if isinstance(dpi, bool) or not isinstance(dpi, int) or dpi < 10:
            raise DataError(f"dpi must be an integer >= 10; got {dpi!r}.")
        buffer = io.BytesIO()
        fig.savefig(buffer, format="png", dpi=dpi)
        data = buffer.getvalue()
        if png_path is not None:
            path = Path(png_path)
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_bytes(data)
        if close:
            pyplot = sys.modules.get("matplotlib.pyplot")
            if pyplot is not None:
                pyplot.close(fig)
        self._n_figures += 1
        label = f"Figure {self._n_figures}."
        alt = html.escape(caption if caption else label, quote=True)
        encoded = base64.b64encode(data).decode("ascii")
        caption_html = (
            f"<figcaption><strong>{label}</strong> {html.escape(caption)}</figcaption>"
            if caption
            else ""
        )
        self._blocks.append(
            f'<figure><img src="data:image/png;base64,{encoded}" alt="{alt}">'
            f"{caption_html}</figure>"
        )
        return self

    # ----------------------------------------------------------------- output
    def to_html(self) -> str:
        """Return the whole report as one HTML document.

        Returns
        -------
        str
        """
        title = html.escape(self.title)
        head = (
            "<!DOCTYPE html>\n"
            '<html lang="en">\n<head>\n<meta charset="utf-8">\n'
            '<meta name="viewport" content="width=device-width, initial-scale=1">\n'
            f'<meta name="generator" content="faultwatch {__version__}">\n'
            f"<title>{title}</title>\n<style>\n{_CSS}\n</style>\n</head>\n"
        )
        parts = [f"<body>\n<main>\n<header><h1>{title}</h1>"]
        if self.subtitle:
            parts.append(f'<p class="subtitle">{html.escape(self.subtitle)}</p>')
        parts.append("</header>")
        if self.table_of_contents:
            parts.append(self._toc_html())
        for block in self._blocks:
            if isinstance(block, _Heading):
                parts.append(
                    f'<h{block.level} id="{block.anchor}">'
                    f"{html.escape(block.text)}</h{block.level}>"
                )
            else:
                parts.append(block)
        parts.append(
            f"<footer>Generated by faultwatch {html.escape(__version__)}.</footer>"
        )
        parts.append("</main>\n</body>\n</html>\n")
        return head + "\n".join(part for part in parts if part)

    def write(self, path: str | Path) -> Path:
        """Write the report to ``path`` (UTF-8), creating parent folders.

        Parameters
        ----------
        path : str or Path
            Output file, conventionally ending in ``.html``.

        Returns
        -------
        Path
            The path written.
        """
        target = Path(path)
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_text(self.to_html(), encoding="utf-8")
        return target

    # ---------------------------------------------------------------- helpers
    def _unique_anchor(self, text: str) -> str:
        base = re.sub(r"[^\w]+", "-", text.lower()).strip("-_") or "section"
        anchor, k = base, 2
        while anchor in self._anchors:
            anchor, k = f"{base}-{k}", k + 1
        self._anchors.add(anchor)
        return anchor

    def _toc_html(self) -> str:
        headings = [b for b in self._blocks if isinstance(b, _Heading)]
        if not headings:
            return ""
        lines = ['<nav class="toc" aria-label="Contents"><h2>Contents</h2>']
        depth = 0
        top = min(h.level for h in headings)
        for heading in headings:
            level = heading.level - top + 1
            if level > depth:
                lines.append("<ul><li>" * (level - depth))
            else:
                lines.append("</li></ul>" * (depth - level) + "</li><li>")
            depth = level
            lines.append(f'<a href="#{heading.anchor}">{html.escape(heading.text)}</a>')
        lines.append("</li></ul>" * depth)
        lines.append("</nav>")
        return "".join(lines)
