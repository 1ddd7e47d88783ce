"""The replay viewer as one offline HTML file: the page template (``viewer.html``: markup, CSS and the plain
JavaScript renderer, a hand-written perspective projection on a 2D canvas; nothing fetched) with the payload
(:mod:`reports.viewer.payload`) embedded as JSON in a ``<script type="application/json">`` block.

Song names, authors and labels reach the page only inside that JSON (``<``, ``>`` and ``&`` escaped, so no
string can close the block) and are set with ``textContent``.
"""

from __future__ import annotations

import json
from importlib import resources
from pathlib import Path

from generator.beatmap.types import Beatmap
from generator.io import write_text_atomic
from reports.viewer.payload import MAX_RATE, ViewerPlay, build_payload

PLACEHOLDER = "__PSP_VIEWER_DATA__"


def embed_json(payload: dict) -> str:
    """``payload`` as JSON safe inside a script block."""
    text = json.dumps(payload, separators=(",", ":"), allow_nan=False)
    return text.replace("<", "\\u003c").replace(">", "\\u003e").replace("&", "\\u0026")


def template() -> str:
    return resources.files("reports.viewer").joinpath("viewer.html").read_text(encoding="utf-8")


def render_viewer(payload: dict) -> str:
    """The whole page for ``payload``."""
    page = template()
    if page.count(PLACEHOLDER) != 1:
        raise RuntimeError("viewer.html must hold the data placeholder exactly once")
    return page.replace(PLACEHOLDER, embed_json(payload))


def write_viewer(
    path: str | Path, beatmap: Beatmap, plays: list[ViewerPlay], rate: float = MAX_RATE, stride: int = 1
) -> Path:
    """Build the viewer page of ``plays`` on ``beatmap`` and write it atomically to ``path``."""
    html = render_viewer(build_payload(beatmap, plays, rate, stride))
    path = Path(path)
    write_text_atomic(path, html)
    return path
