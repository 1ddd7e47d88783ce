"""Render a ``Report`` tree as one self-contained HTML page (figures as PNG data URIs, no network).

The template is a package file loaded with jinja2's PackageLoader with autoescape on: song titles,
player ids and paths are user input. Tables sort on click through a few lines of inline script.
"""

from __future__ import annotations

import base64
import json
import math
import urllib.parse

import jinja2

from reports.tree import Area, FigureBlock, Link, Note, Paragraph, Report, Table, format_value

_ENV = None


def _env() -> jinja2.Environment:
    global _ENV
    if _ENV is None:
        _ENV = jinja2.Environment(
            loader=jinja2.PackageLoader("reports.render", "templates"),
            autoescape=jinja2.select_autoescape(["html", "j2"], default=True),
            trim_blocks=True,
            lstrip_blocks=True,
            undefined=jinja2.StrictUndefined,
        )
        _ENV.filters["fmt"] = format_value
    return _ENV


def _sort_key(v) -> str:
    if isinstance(v, bool):
        return str(int(v))
    if isinstance(v, (int, float)):
        return "" if (isinstance(v, float) and math.isnan(v)) else repr(float(v))
    return str(v)


def _table(t: Table) -> dict:
    cols = [str(c) for c in t.frame.columns]
    rows = []
    for rec in t.frame.itertuples(index=False):
        rows.append(
            [
                {
                    "text": format_value(v.item() if hasattr(v, "item") else v, t.formats.get(c)),
                    "key": _sort_key(v.item() if hasattr(v, "item") else v),
                    "num": isinstance(v.item() if hasattr(v, "item") else v, (int, float)),
                }
                for c, v in zip(cols, rec)
            ]
        )
    return {"kind": "table", "caption": t.caption, "columns": cols, "rows": rows, "key": t.key}


def _link(b: Link) -> dict:
    """A Link's pieces for the template (which escapes each). An href is percent-quoted, so it stays a relative
    address: a ``:`` cannot make it a ``javascript:`` URL."""
    return {
        "kind": "link",
        "parts": [{"text": piece, "href": None if href is None else _relative(href)} for piece, href in b.parts()],
        "embed": _relative(b.embed) if b.embed else None,
    }


def _area(a: Area) -> dict:
    """An Area as a link laid over its figure, placed in percentages of the image so that it stays on its spot
    however the page scales the image; the href is percent-quoted like a Link's (relative, never ``javascript:``)."""
    left, top, right, bottom = (min(max(float(v), 0.0), 1.0) for v in a.box)
    return {
        "href": _relative(a.href),
        "title": a.title,
        "style": f"left:{100 * left:.3f}%;top:{100 * top:.3f}%;"
        f"width:{100 * (right - left):.3f}%;height:{100 * (bottom - top):.3f}%",
    }


def _relative(href: str) -> str:
    return urllib.parse.quote(href, safe="/#=&?,+")


def _block(b) -> dict:
    if isinstance(b, Table):
        return _table(b)
    if isinstance(b, FigureBlock):
        return {
            "kind": "figure",
            "caption": b.caption,
            "key": b.key,
            "src": "data:image/png;base64," + base64.b64encode(b.png()).decode("ascii"),
            "areas": [_area(a) for a in b.areas],
        }
    if isinstance(b, Note):
        return {"kind": "note", "text": b.text}
    if isinstance(b, Link):
        return _link(b)
    if isinstance(b, Paragraph):
        return {"kind": "paragraph", "text": b.text}
    raise TypeError(f"expected a report block, got {type(b).__name__}")


def render_html(report: Report) -> str:
    prov = []
    for k, v in report.provenance.items():
        if isinstance(v, dict):
            prov.append({"name": k, "pre": json.dumps(v, indent=2, sort_keys=True, default=str)})
        else:
            prov.append({"name": k, "text": str(v)})
    return (
        _env()
        .get_template("report.html.j2")
        .render(
            title=report.title,
            subtitle=report.subtitle,
            summary_title=report.summary_title,
            summary=[_block(b) for b in report.summary],
            sections=[
                {"title": s.title, "key": s.key, "blocks": [_block(b) for b in s.blocks]} for s in report.sections
            ],
            provenance=prov,
        )
    )
