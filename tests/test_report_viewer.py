"""The report's links to viewer pages: the Link node (escaped in HTML, plain text in the PDF), Q3's qualitative
viewer written by ``psp report --viewer`` and linked from its section, and the playtest report's link to its page."""

from __future__ import annotations

import base64
import io
import json
import os
import re
import time

import numpy as np
import pandas as pd
import pytest
from PIL import Image

from generator.beatmap import load_beatmap
from generator.io import write_csv_atomic, write_npz_atomic
from psp.cli import main
from psp.cli.report_viewer import qualitative_viewer
from psp.report_files import traces_path
from psp.traces import hand_tracks
from psp.workspace import Workspace
from reports.inputs import load_inputs
from reports.playtest import playtest_report
from reports.render import render_html, render_pdf
from reports.render.browser import Chromium, find_chromium
from reports.sample import write_sample_workspace
from reports.tree import Link, Paragraph, Report, Section
from reports.viewer.qualitative import VIEWER_NAME, qualitative_links, qualitative_plays
from tests.viewer_cases import playtest_case, standing_play, write_map

MAP = "m0003"


def payload(page) -> dict:
    return json.loads(re.search(r'id="psp-data">(.*?)</script>', page.read_text(), re.S).group(1))


def one_block_report(block) -> Report:
    return Report("t", "s", [], [Section("Links", [block], key="links")], {"generated (UTC)": "2026-12-25 00:00:00"})


# ---------- the Link node ----------


def test_link_cuts_its_text_at_the_labels_in_order():
    b = Link("open a.html, then a.html#t=3.", links=[("a.html", "a.html"), ("a.html#t=3", "a.html#t=3")])
    assert b.parts() == [
        ("open ", None),
        ("a.html", "a.html"),
        (", then ", None),
        ("a.html#t=3", "a.html#t=3"),
        (".", None),
    ]
    assert isinstance(b, Paragraph)  # the PDF (and any reader of paragraphs) prints its text
    with pytest.raises(ValueError, match="not in the paragraph"):
        Link("no such words", links=[("viewer", "v.html")]).parts()


def test_link_renders_escaped_and_stays_a_relative_address(tmp_path):
    b = Link(
        'see <b>"x" & y</b> or the page',
        links=[('<b>"x" & y</b>', 'javascript:alert("1")<b>'), ("the page", "v.html#play=0&side")],
    )
    html = render_html(one_block_report(b))
    assert "<b>" not in html and "javascript:" not in html
    assert '<a href="javascript%3Aalert%28%221%22%29%3Cb%3E">&lt;b&gt;&#34;x&#34; &amp; y&lt;/b&gt;</a>' in html
    assert '<a href="v.html#play=0&amp;side">the page</a>' in html
    assert render_pdf(one_block_report(b), tmp_path / "r.pdf") >= 1
    assert (tmp_path / "r.pdf").read_bytes()[:5] == b"%PDF-"


# ---------- psp report --viewer ----------


def traces(tracked: bool = True, poses: bool = True) -> dict:
    """Traces of the shape psp.traces writes: an elite and a novice standing through the viewer test map."""
    data = {
        "map_id": np.array(MAP),
        "elite": np.array("p0001"),
        "novice": np.array("p0002"),
        "skill": np.array([0.9, 0.4]),
        "height": np.array([1.8, 1.6]),
    }
    kinds = [("elite", "generated", 0.0), ("novice", "generated", 0.3), ("elite", "real", 0.1)]
    for who, kind, x in kinds + ([("elite", "tracked", 0.05)] if tracked else []):
        p = standing_play(rate=60.0, head_x=x).poses.astype(np.float32)
        for key, arr in hand_tracks(p).items():
            data[f"{who}_{kind}_{key}"] = arr.astype(np.float32)
        if poses:
            data[f"{who}_{kind}_poses"] = p
    return data


@pytest.fixture(scope="module")
def ws(tmp_path_factory):
    """A sample workspace whose map m0003 is the viewer test map, with traces on it."""
    root = write_sample_workspace(
        tmp_path_factory.mktemp("rv") / "ws", seed=2, n_players=12, n_maps=10, embeds=(2,), seeds=(0,)
    )
    w = Workspace.at(root)
    maps = pd.read_csv(w.maps_csv, dtype=str, keep_default_na=False)
    maps["folder"] = maps["map_id"]
    maps.loc[maps["map_id"] == MAP, "difficulty"] = "Expert"
    write_csv_atomic(w.maps_csv, maps)
    write_map(w.maps_dir / MAP, song_name="Qualitative <test> & co")
    w.synthetic_runs("K").mkdir(parents=True)
    write_npz_atomic(traces_path(w), traces())
    return root


def test_plays_and_views_follow_the_traces():
    tr = traces()
    labels = [p.label for p in qualitative_plays(tr)]
    assert [s.split(": ")[1] for s in labels] == [
        "Robo-Saber rollout (K)",
        "the physics body tracking it (P)",
        "Robo-Saber rollout (K)",
        "real play",
    ]
    assert labels[0].startswith("elite p0001 (skill 0.90)") and labels[2].startswith("novice p0002")
    assert qualitative_plays(tr)[2].recording.height == pytest.approx(1.6)
    assert qualitative_links(tr) == {
        "side": f"{VIEWER_NAME}#play=0&compare=2&side",
        "overlay": f"{VIEWER_NAME}#play=0&compare=1",
    }
    assert qualitative_links(traces(tracked=False)) == {"side": f"{VIEWER_NAME}#play=0&compare=1&side"}


def test_report_writes_the_viewer_and_links_it(ws, capsys):
    assert main(["report", "--workspace", str(ws), "--format", "html", "--bootstrap", "20", "--viewer"]) == 0
    page = ws / "report" / VIEWER_NAME
    assert f"wrote viewer: {page}" in capsys.readouterr().out
    data = payload(page)
    assert data["map"]["song"] == "Qualitative <test> & co" and "<test>" not in page.read_text()
    assert [p["label"].split(" (")[0] for p in data["plays"]] == [
        "elite p0001",
        "elite p0001",
        "novice p0002",
        "elite p0001",
    ]
    assert all(p["n_miss"] == data["map"]["notes"]["n"] for p in data["plays"])  # standing players miss them all
    assert [p["height"] for p in data["plays"]] == [1.8, 1.8, 1.6, 1.8]
    html = (ws / "report" / "report.html").read_text()
    section = html[html.index('id="q3_traces"') :]
    assert f'<a href="{VIEWER_NAME}#play=0&amp;compare=2&amp;side">' in section
    assert f'<a href="{VIEWER_NAME}#play=0&amp;compare=1">' in section
    assert f'<a href="{VIEWER_NAME}">{VIEWER_NAME}</a>' in section
    assert 'data-key="q3_traces"' in section  # the static figure stays (and is the PDF's)
    frame = f'<iframe class="viewer" src="{VIEWER_NAME}#play=0&amp;compare=2&amp;side" sandbox="allow-scripts"'
    assert section.count("<iframe") == 1 and frame in section  # the side-by-side view, embedded


@pytest.mark.skipif(find_chromium() is None, reason="no chromium binary (apt-get install chromium)")
def test_the_embedded_viewer_draws_inside_the_report(ws):
    """In a real browser the report's frame loads the viewer page, whose canvas draws the highway: the frame's
    pixels are the viewer's dark page and vary (a blank frame is one colour, an error page light)."""
    html = ws / "report" / "report.html"
    if not html.exists() or 'class="viewer"' not in html.read_text():
        assert main(["report", "--workspace", str(ws), "--format", "html", "--bootstrap", "20", "--viewer"]) == 0
    with Chromium() as browser:
        assert browser.check(html).console_errors == []
        rect = browser.evaluate(
            "(() => { const f = document.querySelector('iframe.viewer'); f.scrollIntoView();"
            " const r = f.getBoundingClientRect(); return {x: r.x, y: r.y, w: r.width, h: r.height}; })()"
        )
        time.sleep(1.5)  # the lazy frame loads and draws its first frames
        png = base64.b64decode(browser.call("Page.captureScreenshot", session=True, format="png")["data"])
    img = np.asarray(Image.open(io.BytesIO(png)).convert("L"), dtype=float)
    inside = img[
        int(rect["y"]) + 4 : int(rect["y"] + rect["h"]) - 4, int(rect["x"]) + 4 : int(rect["x"] + rect["w"]) - 4
    ]
    assert rect["w"] > 300 and rect["h"] > 300
    assert np.median(inside) < 80, "the frame is not the viewer's dark page (a browser error page is light)"
    assert inside.std() > 10, f"the embedded viewer looks blank (pixel std {inside.std():.1f})"


def test_a_later_report_links_the_page_only_while_it_is_fresh(ws, tmp_path):
    inp = load_inputs(ws)
    beside = {"html": ws / "report" / "report.html"}
    links, written = qualitative_viewer(inp, beside, write=not (ws / "report" / VIEWER_NAME).exists())
    assert links == qualitative_links(inp.traces)
    assert qualitative_viewer(inp, beside, write=False) == (links, None)  # linked, not rewritten
    assert qualitative_viewer(inp, {"html": tmp_path / "r.html"}, write=False) == (None, None)  # none beside it
    later = (ws / "report" / VIEWER_NAME).stat().st_mtime + 10
    os.utime(traces_path(Workspace.at(ws)), (later, later))  # traces retaken since: the page is stale
    assert qualitative_viewer(inp, beside, write=False) == (None, None)


def test_viewer_without_poses_or_traces_is_an_error(tmp_path, capsys):
    root = write_sample_workspace(tmp_path / "ws", seed=2, n_players=12, n_maps=10, embeds=(2,), seeds=(0,))
    assert main(["report", "--workspace", str(root), "--format", "html", "--viewer"]) == 1
    assert "no traces to show" in capsys.readouterr().err
    w = Workspace.at(root)
    w.synthetic_runs("K").mkdir(parents=True)
    write_npz_atomic(traces_path(w), traces(poses=False))
    assert main(["report", "--workspace", str(root), "--format", "html", "--viewer"]) == 1
    assert "holds no poses" in capsys.readouterr().err
    assert not (root / "report" / VIEWER_NAME).exists() and not (root / "report" / "report.html").exists()
    assert main(["report", "--workspace", str(root), "--player", "p0001", "--viewer"]) == 1
    assert "not a player's" in capsys.readouterr().err


# ---------- psp playtest --viewer ----------


def test_playtest_report_links_its_viewer(tmp_path):
    bm = load_beatmap(write_map(tmp_path / "map"))
    data = playtest_case(bm, {"a0": 0.9, "a1": 0.1, "a2": 0.5}, [2, 0, 1], viewer="playtest-m&<x>-viewer.html")
    html = render_html(playtest_report(data))
    section = html[html.index('id="failures"') :]
    assert '<a href="playtest-m&amp;%3Cx%3E-viewer.html">playtest-m&amp;&lt;x&gt;-viewer.html</a>' in section
    assert re.search(r'<a href="playtest-m&amp;%3Cx%3E-viewer.html#t=\d+&amp;autoplay">', section)
    data.viewer = ""
    assert "viewer.html" not in render_html(playtest_report(data))
    data.selection, data.n_traj = "skill", 32  # the provenance names the candidate rule the rollouts used
    html = render_html(playtest_report(data))
    assert "skill-matched of 32 a chunk" in html and "best of 32" not in html
