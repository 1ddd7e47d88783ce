"""The playtest report's failures figure links its spikes to the viewer page (issue 29): the areas land on the
spikes of the exported PNG, render in HTML as escaped, relative links laid over the image, and a click on a spike
in a real browser opens the viewer at that time."""

from __future__ import annotations

import base64
import io
import json
import time
from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest
from PIL import Image

from generator.beatmap import load_beatmap
from reports.figures.style import new_figure
from reports.playtest import SPIKE_WIDTH, SPIKES, _timeline_block, playtest_report
from reports.render import render_html, render_pdf
from reports.render.browser import BrowserError, Chromium, find_chromium
from reports.tree import FIGURE_DPI, Area, FigureBlock, Report, Section
from tests.viewer_cases import playtest_case, write_map

NO_BROWSER = pytest.mark.skipif(find_chromium() is None, reason="no chromium binary (apt-get install chromium)")


def spike_notes(spike: int, seconds: int = 120, agents: int = 4) -> pd.DataFrame:
    """One band of ``agents`` failing one note a second, except at ``spike`` s where each fails five."""
    rows = []
    for a in range(agents):
        for s in range(seconds):
            for k in range(5 if s == spike else 1):
                rows.append({"player_id": f"a{a}", "band": 0, "time": s + 0.1 + 0.15 * k, "failed": s % 3 == 0})
    notes = pd.DataFrame(rows)
    notes.loc[notes["time"].between(spike, spike + 1), "failed"] = True
    return notes


def timeline_data(notes: pd.DataFrame, viewer: str = "v.html", duration: float = 120.0):
    return SimpleNamespace(notes=notes, note_times=np.sort(notes["time"].unique()), duration=duration, viewer=viewer)


def coloured_peak(png: bytes, right_of: float) -> tuple[float, float]:
    """(x, y) pixel of the highest strongly coloured pixel right of ``right_of`` (image fraction): the peak of a
    failure curve, found in the image alone (the legend's samples lie left of it; text, grid and bars are grey)."""
    img = np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(int)
    colour = img.max(axis=2) - img.min(axis=2) > 80
    colour[:, : int(right_of * img.shape[1])] = False
    ys, xs = np.nonzero(colour)
    top = ys.min()
    return float(xs[ys == top].mean()), float(top)


# ---------- where the areas are ----------


def test_the_areas_land_on_the_spikes_of_the_exported_png():
    T = 83
    block = _timeline_block(timeline_data(spike_notes(T)), {0: "all"})
    assert 1 <= len(block.areas) <= SPIKES
    first = block.areas[0]
    assert first.href == f"v.html#t={T - 1}&autoplay" and first.title.startswith(f"{T}-{T + 1} s: ")
    left, top, right, bottom = first.box
    ax = block.figure.axes[0]
    to_data = ax.figure.transFigure + ax.transData.inverted()
    t = to_data.transform([((left + right) / 2, 1.0 - (top + bottom) / 2)])[0, 0]
    assert abs(t - (T + 0.5)) <= 1.0, t  # the area's centre is the spike's second
    png = block.png()
    w, h = Image.open(io.BytesIO(png)).size
    assert (w, h) == (round(6.8 * FIGURE_DPI), round(4.2 * FIGURE_DPI))  # whole canvas: its fractions are the areas'
    x, y = coloured_peak(png, right_of=0.4)
    assert abs(x - w * (left + right) / 2) <= 2.0  # the curve's peak in the picture is the area's centre
    assert top * h <= y <= bottom * h
    spans = sorted((a.box[0], a.box[2]) for a in block.areas)
    assert all(a[1] <= b[0] for a, b in zip(spans, spans[1:]))  # no two areas overlap
    assert all(a.box[2] - a.box[0] >= SPIKE_WIDTH - 1e-9 for a in block.areas)  # a one-second bin is widened to click


def test_spikes_are_the_busiest_seconds_and_none_without_failures_or_viewer():
    notes = spike_notes(30, seconds=40)
    block = _timeline_block(timeline_data(notes, duration=40.0), {0: "all"})
    seconds = [int(a.title.split("-")[0]) for a in block.areas]
    assert seconds[0] == 30 and len(seconds) == SPIKES
    assert all(s % 3 == 0 for s in seconds)  # only seconds with failures: every third, and the spike
    calm = notes.assign(failed=False)
    assert _timeline_block(timeline_data(calm, duration=40.0), {0: "all"}).areas == []
    plain = _timeline_block(timeline_data(notes, viewer="", duration=40.0), {0: "all"})
    assert plain.areas == [] and plain.figure.get_layout_engine() is not None  # untouched: still laid out, cropped
    assert Image.open(io.BytesIO(plain.png())).size != (round(6.8 * FIGURE_DPI), round(4.2 * FIGURE_DPI))


# ---------- in HTML ----------


def test_areas_render_escaped_as_relative_links_over_the_figure(tmp_path):
    fig, ax = new_figure(4, 3)
    ax.plot([0, 1], [0, 1])
    areas = [
        Area((0.1, 0.2, 0.3, 0.9), 'javascript:alert("1")<b>', 'a <b>"title"</b> & co'),
        Area((0.5, 0.0, 0.6, 1.0), "v.html#t=3&autoplay", "three"),
    ]
    report = Report("t", "s", [], [Section("F", [FigureBlock("cap", fig, key="f", areas=areas)], key="f")], {})
    html = render_html(report)
    assert "<b>" not in html and "javascript:" not in html
    assert (
        '<a class="area" href="javascript%3Aalert%28%221%22%29%3Cb%3E" title="a &lt;b&gt;&#34;title&#34;&lt;/b&gt; '
        '&amp; co" aria-label="a &lt;b&gt;&#34;title&#34;&lt;/b&gt; &amp; co" '
        'style="left:10.000%;top:20.000%;width:20.000%;height:70.000%"></a>'
    ) in html
    assert '<a class="area" href="v.html#t=3&amp;autoplay" title="three"' in html
    assert render_pdf(report, tmp_path / "r.pdf") >= 1  # the PDF has the figure, not the areas


# ---------- in a browser ----------


def playtest_with_viewer(tmp_path):
    """The viewer test map played by five standing agents: all fail the note at 12 s, one also the one at 4 s;
    the viewer page and the HTML report written beside each other."""
    from reports.viewer.playtest import write_playtest_viewer

    bm = load_beatmap(write_map(tmp_path / "map"))
    skill = {"a0": 0.9, "a1": 0.1, "a2": 0.5, "a3": 0.3, "a4": 0.7}
    failed = lambda p, notes: (notes.time == 12.0) | ((notes.time == 4.0) & (p == "a1"))  # noqa: E731
    data = playtest_case(bm, skill, [4, 0, 2, 1, 3], failed=failed, score=0.0, plays=True)
    report = tmp_path / "playtest-m.html"
    data.viewer = write_playtest_viewer(data, {"html": report}).name
    report.write_text(render_html(playtest_report(data)), encoding="utf-8")
    return report


def page_state(browser: Chromium) -> dict | None:
    """Where the page is and, on the viewer once it is ready, its state (None while it navigates)."""
    try:
        return browser.evaluate(
            "({href: location.href, state: window.pspViewer && window.pspViewer.ready ? window.pspViewer.state()"
            " : null})"
        )
    except BrowserError:
        return None


@NO_BROWSER
def test_clicking_a_spike_of_the_failures_figure_opens_the_viewer_there(tmp_path):
    from tests.test_viewer import click

    report = playtest_with_viewer(tmp_path)
    with Chromium(width=700, height=700) as b:  # narrower than the image: the page scales it down
        assert b.check(report).console_errors == []
        img = b.evaluate(
            "(() => { const i = document.querySelector('figure[data-key=timeline] img'); i.scrollIntoView();"
            " const r = i.getBoundingClientRect(); return {x: r.left, y: r.top, w: r.width, h: r.height,"
            " nw: i.naturalWidth, nh: i.naturalHeight, src: i.src}; })()"
        )
        assert img["w"] < img["nw"]
        png = base64.b64decode(img["src"].split(",", 1)[1])
        px, py = coloured_peak(png, right_of=0.5)  # the 12 s spike, found in the picture
        scale = img["w"] / img["nw"]
        click(b, img["x"] + px * scale, img["y"] + (py + 6) * scale)
        deadline, seen = time.monotonic() + 30, None
        while time.monotonic() < deadline:
            seen = page_state(b)
            if seen and seen["state"]:
                break
            time.sleep(0.2)
        assert seen and seen["state"], json.dumps(seen)
        assert seen["href"].endswith("playtest-m-viewer.html#t=11&autoplay")
        assert 11.0 <= seen["state"]["t"] <= 12.5 and seen["state"]["playing"]
