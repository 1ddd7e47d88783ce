"""User text that reaches HTML (issue 28): song names, authors, player and map ids holding markup are shown as text
in the evaluation report, the player report and the playtest page. Checked twice: the escaped source, and the page
loaded in headless Chromium where each payload would set ``window.__pwned`` (read back over CDP Runtime.evaluate).
Chromium-less machines skip the browser half."""

from __future__ import annotations

import re
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from reports import build
from reports.render import html as html_mod
from reports.render.browser import Chromium, find_chromium
from reports.sample import write_sample_workspace

PLAYER = "<script>window.__pwned='player'</script>"
MAP = '"><img src=x onerror="window.__pwned=\'map\'">'
SONG = "</title><script>window.__pwned='song'</script>"
AUTHOR = "<svg onload=\"window.__pwned='author'\"></svg>&amp;"
PAYLOADS = (PLAYER, MAP, SONG, AUTHOR)
NO_BROWSER = pytest.mark.skipif(
    find_chromium() is None, reason="headless Chromium not installed (apt-get install chromium)"
)
TEMPLATES = Path(html_mod.__file__).parent / "templates"


def _poison(root: Path) -> None:
    """Rename player p0001 and map m0001 to payloads in every CSV of the workspace."""
    for csv in root.rglob("*.csv"):
        df = pd.read_csv(csv, dtype=str, keep_default_na=False)
        for col in ("player_id", "map_id"):
            if col in df.columns:
                df[col] = df[col].replace({"p0001": PLAYER, "m0001": MAP})
        for col in [c for c in df.columns if c in ("song", "song_name", "name", "title", "author", "mapper")]:
            df[col] = SONG if col != "author" else AUTHOR
        df.to_csv(csv, index=False)


@pytest.fixture(scope="module")
def pages(tmp_path_factory) -> dict[str, Path]:
    from reports.playtest import playtest_report

    root = write_sample_workspace(
        tmp_path_factory.mktemp("hostile") / "ws", seed=3, n_players=16, n_maps=12, embeds=(2,), seeds=(0,)
    )
    _poison(root)
    out = {"report": build.write_report(root, formats="html", n_boot=20)["html"]}
    recs = pd.DataFrame({"map_id": [MAP, "m0002"], "y_pred": [0.7, 0.6], "y_std": [0.03, 0.05], "p_band": [0.8, 0.6]})
    out["player"] = build.write_player_report(
        root, PLAYER, formats="html", recommendations=recs, out=root / "report" / "player.html"
    )["html"]
    page = playtest_report(_playtest_data())
    out["playtest"] = build.write_tree(page, {"html": root / "report" / "playtest.html"})["html"]
    return out


def _playtest_data():
    from psp.playtest import PlaytestData, band_labels

    rng = np.random.default_rng(0)
    ids = [PLAYER] + [f"p{i}" for i in range(1, 8)]
    panel = band_labels(pd.DataFrame({"player_id": ids, "skill": np.linspace(0.4, 0.9, 8), "stratum": range(8)}))
    panel = panel.assign(score=np.linspace(0.5, 0.8, 8), bombs_hit=0, walls_hit=1)
    times = np.sort(rng.uniform(1, 20, 60))
    notes = pd.concat(
        [
            pd.DataFrame(
                {
                    "player_id": p,
                    "band": b,
                    "note": np.arange(60),
                    "time": times,
                    "x": rng.integers(0, 4, 60),
                    "y": rng.integers(0, 3, 60),
                    "direction": rng.integers(0, 9, 60),
                    "failed": rng.random(60) < 0.3,
                }
            )
            for p, b in zip(panel["player_id"], panel["band"])
        ],
        ignore_index=True,
    )
    return PlaytestData(
        MAP,
        f"{SONG} by {AUTHOR} · Expert",
        "Expert",
        20.0,
        panel,
        notes,
        times,
        3,
        2,
        {"difficulty": "Expert", "maps": 10, "denser_than": 0.4, "harder_than": 0.7, "scored_maps": 9},
        1.0,
        generator=AUTHOR,
    )


def _tags(text: str) -> list[tuple[str, list]]:
    out = []

    class P(HTMLParser):
        def handle_starttag(self, tag, attrs):
            out.append((tag, attrs))

    P().feed(text)
    return out


def _text(text: str) -> str:
    out = []

    class P(HTMLParser):
        def handle_data(self, data):
            out.append(data)

    P(convert_charrefs=True).feed(text)
    return "".join(out)


def test_the_template_escapes_and_marks_nothing_safe():
    env = html_mod._env()
    assert env.autoescape("report.html.j2") is True
    for t in TEMPLATES.iterdir():
        text = t.read_text()
        assert not re.search(r"\|\s*safe\b|autoescape\s+false|Markup", text), t.name
    for py in Path(html_mod.__file__).parents[1].rglob("*.py"):
        assert "Markup(" not in py.read_text(), py


@pytest.mark.parametrize("which", ["report", "player", "playtest"])
def test_payloads_are_escaped_in_the_source(pages, which):
    text = pages[which].read_text()
    for raw in PAYLOADS:
        assert raw not in text, f"{which}: raw payload {raw!r} in the HTML"
    assert "window.__pwned=" in text  # the payloads reached the page (as text, below)
    # parsed as a browser would: at most the template's own sorter script, no event-handler attribute, no
    # element the payloads would have made
    tags = _tags(text)
    assert sum(t == "script" for t, _ in tags) <= 1
    assert not [(t, a) for t, attrs in tags for a, _ in attrs if a.startswith("on")]
    assert not [t for t, attrs in tags if t in ("svg", "iframe") or (t == "img" and ("src", "x") in attrs)]


@pytest.mark.parametrize("which", ["report", "player", "playtest"])
def test_each_payload_shows_as_text(pages, which):
    text = pages[which].read_text()
    shown = {"report": (MAP,), "player": (PLAYER,), "playtest": (SONG, AUTHOR)}[which]  # the report shows maps
    for raw in shown:
        assert raw in _text(text), (which, raw)  # the parsed page's text holds the payload verbatim


@NO_BROWSER
def test_no_payload_runs_in_headless_chromium(pages):
    with Chromium() as browser:
        for which, path in pages.items():
            page = browser.check(path)
            assert browser.evaluate("typeof window.__pwned") == "undefined", (which, browser.evaluate("window.__pwned"))
            made = "document.querySelectorAll('img[src=\"x\"], svg[onload], script:not(:last-of-type)').length"
            assert browser.evaluate(made) == 0, which
            body = browser.evaluate("document.body.innerText")
            if which == "playtest":
                assert SONG in body and "window.__pwned='author'" in body and SONG in page.title
            else:
                assert (MAP if which == "report" else PLAYER) in body
            assert page.console_errors == [], (which, page.console_errors)


@NO_BROWSER
def test_the_browser_check_can_fail(tmp_path):
    """Control: the same check sees a payload that is not escaped (so a passing test means escaped, not blind)."""
    bad = tmp_path / "bad.html"
    bad.write_text(f"<html><head><title>t</title></head><body>{PLAYER}{MAP}</body></html>")
    with Chromium() as browser:
        browser.check(bad)
        assert browser.evaluate("typeof window.__pwned") == "string"


def test_a_map_id_with_dollar_signs_renders_in_the_pdf(tmp_path):
    from reports.tree import Paragraph, Report

    report = Report(
        title=r"map $\frac{x}{$",
        subtitle="s",
        summary_title="t",
        summary=[Paragraph(r"$\frac{x}{$")],
        sections=[],
        provenance={},
    )
    build.write_tree(report, {"pdf": tmp_path / "r.pdf"})
