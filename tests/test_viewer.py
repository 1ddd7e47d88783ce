"""The offline replay viewer (reports.viewer, ``psp view``): what it embeds, and the page in a real browser.

The payload checks run everywhere; the browser checks need a Chromium binary (skipped cleanly without one)
and the king-for-a-day checks the shared real data (skipped without it).
"""

from __future__ import annotations

import base64
import io
import json
import re
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from generator.beatmap import load_beatmap
from generator.errors import PspError, ReplayError
from generator.replay import load_recording, resample
from generator.torchsaber import simulate
from generator.torchsaber.events import recorded_outcomes
from generator.torchsaber.placement import positions
from generator.torchsaber.scene import prepare_scene
from psp.cli import main
from reports.render.browser import Chromium, find_chromium
from reports.viewer import ViewerPlay, build_payload, render_viewer, write_viewer
from tests.viewer_cases import GOOD_NOTE_TIME, MISS_NOTE_TIME, cutting_play, playtest_case, standing_play, write_map

NO_BROWSER = pytest.mark.skipif(find_chromium() is None, reason="no chromium binary (apt-get install chromium)")


def unpack(s: str, dtype) -> np.ndarray:
    return np.frombuffer(base64.b64decode(s), dtype=np.dtype(dtype).newbyteorder("<"))


@pytest.fixture(scope="module")
def synthetic(tmp_path_factory):
    """The synthetic map, a standing play (every note missed) and one that cuts the blue dot, and their page."""
    root = tmp_path_factory.mktemp("viewer")
    bm = load_beatmap(write_map(root / "map"))
    plays = [
        ViewerPlay("standing", standing_play()),
        ViewerPlay("cutting", cutting_play(head_x=0.4, sway=0.1, hands_x=1.5, source="synthetic:cutting")),
    ]
    page = write_viewer(root / "viewer.html", bm, plays)
    return bm, plays, page


# ---------- what the page embeds ----------


def test_note_samples_are_placements_positions(synthetic):
    bm, plays, _ = synthetic
    p = build_payload(bm, plays[:1])["plays"][0]
    tr = p["tracks"]["notes"]
    start, count = unpack(tr["start"], np.int32), unpack(tr["count"], np.uint16)
    xyz = unpack(tr["xyz"], np.int16).reshape(-1, 3) * tr["scale"]
    assert tr["samples"] == count.sum() > 0 and (count > 0).all() and tr["scale"] <= 2e-3
    rec = resample(plays[0].recording, p["rate"])
    scene = prepare_scene(bm, rec.height, None, device="cpu")
    off = np.concatenate(([0], np.cumsum(count)[:-1])).astype(int)
    for i in range(len(bm.notes)):
        frames = start[i] + np.arange(count[i])
        t = torch.as_tensor(rec.times[frames], dtype=torch.float64)
        want = positions(
            scene.notes.take(torch.full((len(frames),), i)),
            t,
            torch.as_tensor(rec.poses[frames, 0, 2], dtype=torch.float32),
        ).numpy()
        np.testing.assert_allclose(xyz[off[i] : off[i] + count[i]], want, atol=tr["scale"] / 2 + 1e-5)
        # in view from two half jumps before the note's time to AFTER_S after it
        assert rec.times[frames[0]] == pytest.approx(bm.notes.time[i] - 2 * scene.notes.hjd, abs=1 / p["rate"])
        assert rec.times[frames[-1]] == pytest.approx(bm.notes.time[i] + p["tracks"]["after"], abs=1 / p["rate"])


def test_poses_are_quantised_at_30_hz(synthetic):
    bm, plays, _ = synthetic
    p = build_payload(bm, plays[:1])["plays"][0]
    rec = resample(plays[0].recording, 30.0)
    q = unpack(p["poses"], np.int16).reshape(-1, 3, 7).astype(float)
    assert p["rate"] == 30.0 and p["frames"] == len(rec.times) == q.shape[0]
    np.testing.assert_allclose(q[..., :3] / 1000, rec.poses[..., :3], atol=5.1e-4)
    np.testing.assert_allclose(q[..., 3:] / 32767, rec.poses[..., 3:], atol=2e-5)
    with pytest.raises(ReplayError, match="display rate"):
        build_payload(bm, plays[:1], rate=60.0)


def test_left_handed_play_is_shown_mirrored_as_torchsaber_judges_it(synthetic):
    import dataclasses

    from generator.torchsaber.simulate import mirror_poses

    bm, plays, _ = synthetic
    rec = dataclasses.replace(plays[1].recording, left_handed=True)
    p = build_payload(bm, [ViewerPlay("lefty", rec)])["plays"][0]
    q = unpack(p["poses"], np.int16).reshape(-1, 3, 7).astype(float)
    want = mirror_poses(resample(rec, 30.0).poses)
    assert p["left_handed"] is True
    np.testing.assert_allclose(q[..., :3] / 1000, want[..., :3], atol=5.1e-4)
    np.testing.assert_allclose(q[:, 0, 0] / 1000, -resample(rec, 30.0).poses[:, 0, 0], atol=5.1e-4)  # head x


def test_a_play_that_stops_early_still_shows_the_notes_it_missed(synthetic):
    bm = synthetic[0]
    p = build_payload(bm, [ViewerPlay("quitter", standing_play(seconds=5.0))])["plays"][0]
    count = unpack(p["tracks"]["notes"]["count"], np.uint16)
    assert p["frames"] == 150 and (count > 0).all()  # 5 s of poses; notes up to 12.5 s in view
    assert p["n_miss"] == len(bm.notes)


def test_outcomes_are_torchsabers(synthetic):
    bm, plays, _ = synthetic
    res = simulate(bm, plays[0].recording, device="cpu")
    p = build_payload(bm, plays[:1])["plays"][0]
    o = p["outcomes"]
    assert unpack(o["outcome"], np.int8).tolist() == res.outcome.tolist() == [2] * len(bm.notes)
    assert unpack(o["wall_hit"], np.uint8).tolist() == res.wall_hit.astype(int).tolist() == [0, 1]
    assert (p["n_miss"], p["wall_hits"], p["bomb_hits"]) == (len(bm.notes), 1, 0)
    walls = p["tracks"]["walls"]
    box = unpack(walls["box"], np.int16).reshape(-1, 8) * walls["scale"]
    assert walls["n"] == 2 and box[1, 0] == pytest.approx(-0.6) and box[1, 1] == pytest.approx(0.6)
    assert p["tracks"]["arc_heads"]["samples"] > 0 and p["tracks"]["arc_tails"]["samples"] > 0


def test_user_strings_cannot_break_out_of_the_data_block(tmp_path):
    evil = "</script><script>window.pwned=1</script> & <b>"
    bm = load_beatmap(write_map(tmp_path / "map", song_name=evil))
    html = render_viewer(build_payload(bm, [ViewerPlay(evil, standing_play(seconds=6.0))]))
    assert evil not in html and "window.pwned=1</script>" not in html
    block = re.search(r'<script type="application/json" id="psp-data">(.*?)</script>', html, re.S).group(1)
    data = json.loads(block)
    assert data["map"]["song"] == evil and data["plays"][0]["label"] == evil
    page = html.replace(block, "")  # nothing fetched: no URL, no script or stylesheet from elsewhere
    assert not re.search(r"https?:|//cdn|<(script|link|img)[^>]+(src|href)=|@import|fetch\(|XMLHttpRequest", page)


def test_write_viewer_refuses_no_plays_and_leaves_nothing(tmp_path, synthetic):
    bm = synthetic[0]
    with pytest.raises(PspError, match="at least one play"):
        write_viewer(tmp_path / "v.html", bm, [])
    assert not list(tmp_path.iterdir())


# ---------- psp view ----------


def test_cli_view_bad_input_exits_1_and_writes_nothing(tmp_path, capsys):
    mapdir = tmp_path / "map"
    write_map(mapdir)
    out = tmp_path / "v.html"
    assert main(["view", "--map", str(mapdir), "--replay", str(tmp_path / "absent.bsor"), "--out", str(out)]) == 1
    assert "absent.bsor" in capsys.readouterr().err
    junk = tmp_path / "junk.bsor"
    junk.write_bytes(b"not a replay at all")
    assert main(["view", "--map", str(mapdir), "--replay", str(junk), "--out", str(out)]) == 1
    assert "junk.bsor" in capsys.readouterr().err
    assert not out.exists() and not list(tmp_path.glob(".v.html*"))


def test_cli_view_real_replays(real_data, tmp_path, capsys):
    replay = real_data / "replays" / "naughty-little-demon-easy.bsor"
    mapdir = real_data / "maps" / "naughty-little-demon"
    out = tmp_path / "nld.html"
    args = ["view", "--map", str(mapdir), "--replay", str(replay), "--replay", str(replay), "--out", str(out)]
    assert main(args + ["--label", "only-one"]) == 1
    assert "--label" in capsys.readouterr().err and not out.exists()
    assert main(args + ["--label", "first", "--label", "second"]) == 0
    html = out.read_text()
    data = json.loads(re.search(r'id="psp-data">(.*?)</script>', html, re.S).group(1))
    rec = load_recording(replay)
    res = simulate(load_beatmap(mapdir, "Easy", "Standard"), rec, device="cpu")
    assert [p["label"] for p in data["plays"]] == ["first", "second"]
    assert data["map"]["difficulty"] == "Easy" and data["map"]["notes"]["n"] == len(res.outcome)
    assert unpack(data["plays"][0]["outcomes"]["outcome"], np.int8).tolist() == res.outcome.tolist()
    assert "#autoplay" in capsys.readouterr().out


def test_cli_view_refuses_replays_of_two_difficulties(real_data, tmp_path):
    out = tmp_path / "v.html"
    replays = real_data / "replays"
    args = [
        "view",
        "--map",
        str(real_data / "maps" / "bang"),
        "--replay",
        str(replays / "bang-normal.bsor"),
        "--replay",
        str(replays / "naughty-little-demon-easy.bsor"),
        "--out",
        str(out),
    ]
    assert main(args) == 1 and not out.exists()


# ---------- in a browser ----------


def open_page(browser: Chromium, page: Path, fragment: str = ""):
    url = page.resolve().as_uri() + fragment
    check = browser.check(url)
    assert check.console_errors == []
    assert browser.evaluate("!!(window.pspViewer && window.pspViewer.ready)")
    return check


def state(browser: Chromium) -> dict:
    return browser.evaluate("window.pspViewer.state()")


def pixel_at(browser: Chromium, t: float, point: dict) -> tuple[int, int, int]:
    """The screen's colour (median of a 3 × 3 patch) at ``point`` with the view paused at song time ``t``."""
    from PIL import Image

    browser.evaluate(f"window.pspViewer.pause(); window.pspViewer.seek({t})")
    png = base64.b64decode(browser.call("Page.captureScreenshot", session=True, format="png")["data"])
    img = Image.open(io.BytesIO(png)).convert("RGB")
    x, y = int(round(point["x"])), int(round(point["y"]))
    patch = np.array([img.getpixel((x + dx, y + dy)) for dx in (-1, 0, 1) for dy in (-1, 0, 1)])
    return tuple(int(v) for v in np.median(patch, axis=0))


def is_red(c) -> bool:
    return c[0] > 120 and c[0] > 2 * c[1] and c[0] > 2 * c[2]


def is_blue(c) -> bool:
    return c[2] > 120 and c[2] > 1.5 * c[0] and c[2] > c[1]


def click(browser: Chromium, x: float, y: float, to: tuple[float, float] | None = None) -> None:
    def mouse(kind, px, py, buttons):
        browser.call(
            "Input.dispatchMouseEvent",
            session=True,
            type=kind,
            x=px,
            y=py,
            button="left",
            buttons=buttons,
            clickCount=1,
        )

    mouse("mousePressed", x, y, 1)
    if to:
        for k in range(1, 6):
            mouse("mouseMoved", x + (to[0] - x) * k / 5, y + (to[1] - y) * k / 5, 1)
    mouse("mouseReleased", *(to or (x, y)), 0)


def wait_for(browser: Chromium, cond: str, timeout: float = 20.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if browser.evaluate(cond):
            return True
        time.sleep(0.1)
    raise AssertionError(f"timed out waiting for {cond}: {state(browser)}")


@NO_BROWSER
def test_page_autoplays_scrubs_to_the_miss_and_shows_it(synthetic, tmp_path):
    _, _, page = synthetic
    with Chromium(width=1200, height=860) as b:
        open_page(b, page, "#autoplay")
        wait_for(b, "window.pspViewer.state().playing && window.pspViewer.state().t > 0.3")
        b.evaluate("window.pspViewer.pause()")
        # scrub on the timeline below its failure rows: the view goes where the click is
        pt = b.evaluate(f"window.pspViewer.timelinePoint({MISS_NOTE_TIME})")
        click(b, pt["x"], pt["y"])
        assert state(b)["t"] == pytest.approx(MISS_NOTE_TIME, abs=0.05)
        # the miss's lane, where the red note is 0.2 s before its time: dark, then red, then dark again
        at = b.evaluate(f"window.pspViewer.noteScreen(0, {MISS_NOTE_TIME - 0.2})")
        colours = [pixel_at(b, t, at) for t in (MISS_NOTE_TIME - 1.0, MISS_NOTE_TIME - 0.2, MISS_NOTE_TIME + 0.6)]
        assert [is_red(c) for c in colours] == [False, True, False], colours
        # hovering the note names it and TorchSaber's verdict
        b.evaluate(f"window.pspViewer.seek({MISS_NOTE_TIME - 0.2})")
        b.call("Input.dispatchMouseEvent", session=True, type="mouseMoved", x=at["x"], y=at["y"])
        wait_for(b, "!document.getElementById('tip').hidden")
        tip = b.evaluate("document.getElementById('tip').textContent")
        assert "note 0 (red down, lane 1, layer 0, 4.000 s)" in tip and "TorchSaber: miss" in tip
        b.evaluate(f"window.pspViewer.seek({MISS_NOTE_TIME + 0.05})")
        status = state(b)["status"]
        assert "note 0 (red down, lane 1, layer 0, 4.000 s) -> miss" in status
        assert "standing: score 0.000, 0 good, 0 bad, 7 miss, 0 bombs, 1 walls hit" in status
        shot = b.call("Page.captureScreenshot", session=True, format="png")["data"]
        (tmp_path / "viewer-synthetic-miss.png").write_bytes(base64.b64decode(shot))


@NO_BROWSER
def test_failure_marks_speed_orbit_and_side_by_side(synthetic):
    _, _, page = synthetic
    with Chromium(width=1200, height=860) as b:
        open_page(b, page, "#compare=1&side&speed=0.25")
        s = state(b)
        assert (s["second"], s["layout"], s["speed"], s["playing"]) == (1, "side", 0.25, False)
        assert "standing:" in s["status"] and "cutting:" in s["status"]
        # the compared play's notes are drawn in the right half
        left = b.evaluate(f"window.pspViewer.noteScreen(0, {MISS_NOTE_TIME - 0.2}, 0)")
        right = b.evaluate(f"window.pspViewer.noteScreen(0, {MISS_NOTE_TIME - 0.2}, 1)")
        width = b.evaluate("document.getElementById('view').getBoundingClientRect().width")
        assert left["x"] < width / 2 < right["x"]
        # a click on a failure mark jumps to half a second before it
        fails = b.evaluate("window.pspViewer.failures(0)")
        assert [f["kind"] for f in fails] == ["miss"] * 7 + ["wall"]
        pt = b.evaluate(f"window.pspViewer.timelinePoint({fails[1]['t']})")
        top = b.evaluate("document.getElementById('timeline').getBoundingClientRect().top")
        click(b, pt["x"] + 2, top + 10)
        assert state(b)["t"] == pytest.approx(fails[1]["t"] - 0.5, abs=1e-3)
        # next-failure button
        b.evaluate("document.getElementById('nextfail').click()")
        assert state(b)["t"] == pytest.approx(fails[2]["t"] - 0.5, abs=1e-3)
        # speed menu
        b.evaluate("const s = document.getElementById('speed'); s.value = '2'; s.dispatchEvent(new Event('change'))")
        assert state(b)["speed"] == 2
        # orbit by dragging the view
        r = b.evaluate(
            "(() => { const r = document.getElementById('view').getBoundingClientRect();"
            " return {x: r.left + r.width / 2, y: r.top + r.height / 2}; })()"
        )
        click(b, r["x"], r["y"], to=(r["x"] + 200, r["y"] + 50))
        s2 = state(b)
        assert s2["yaw"] == pytest.approx(200 * 0.006, abs=0.05) and s2["pitch"] > s["pitch"]


@NO_BROWSER
def test_a_well_cut_note_vanishes_at_its_cut_with_its_points(synthetic):
    bm, plays, page = synthetic
    res = simulate(bm, plays[1].recording, device="cpu")
    assert res.outcome[1] == 0 and (res.outcome[[0, 2, 3, 4, 5, 6]] == 2).all()
    cut = float(res.cut_time[1])
    with Chromium(width=1200, height=860) as b:
        open_page(b, page, "#play=1")
        at = b.evaluate(f"window.pspViewer.noteScreen(1, {cut - 0.05})")
        colours = [pixel_at(b, t, at) for t in (cut - 0.05, cut + 0.05)]
        assert [is_blue(c) for c in colours] == [True, False], colours
        b.evaluate(f"window.pspViewer.seek({GOOD_NOTE_TIME + 0.01})")
        pre, post = round(70 * res.pre[1]), round(30 * res.post[1])
        acc = round(15 * (1 - min(1.0, res.cut_distance[1] / 0.3)))
        assert (
            f"note 1 (blue dot, lane 2, layer 1, 6.000 s) -> good: pre {pre}/70, post {post}/30, "
            f"accuracy {acc}/15 = {pre + post + acc} points"
        ) in state(b)["status"]
        assert "cutting: score" in state(b)["status"] and ", 1 good, 0 bad, 6 miss" in state(b)["status"]


@NO_BROWSER
def test_hostile_song_name_is_text(tmp_path):
    evil = "</script><script>window.pwned=1</script><img src=x onerror=window.pwned=2>"
    bm = load_beatmap(write_map(tmp_path / "map", song_name=evil))
    page = write_viewer(tmp_path / "v.html", bm, [ViewerPlay(evil, standing_play(seconds=6.0))])
    with Chromium() as b:
        open_page(b, page)
        assert b.evaluate("window.pwned === undefined && document.images.length === 0")
        assert b.evaluate("document.getElementById('title').textContent").startswith(evil)


@NO_BROWSER
@pytest.mark.slow
def test_king_for_a_day_miss_in_the_browser(real_data, tmp_path):
    """A miss TorchSaber and the game agree on (the replay has 9 recorded misses): its lane turns the note's
    colour as it arrives, and the status names it."""
    replay = real_data / "replays" / "king-for-a-day-expertplus.bsor"
    rec = load_recording(replay)
    bm = load_beatmap(real_data / "maps" / "king-for-a-day", "ExpertPlus", "Standard")
    res = simulate(bm, rec, device="cpu")
    recorded = recorded_outcomes(bm, rec.events)[0]
    assert (recorded == 2).sum() == 9
    both = np.flatnonzero((res.outcome == 2) & (recorded == 2))
    t_notes = bm.notes.time
    # the agreed miss with the fewest other notes around it (a clean lane to look at)
    crowd = [int((np.abs(t_notes - t_notes[i]) < 1.2).sum()) for i in both]
    i = int(both[int(np.argmin(crowd))])
    page = write_viewer(tmp_path / "kfad.html", bm, [ViewerPlay("player-c", rec, res)])
    assert page.stat().st_size < 2_000_000
    is_colour = is_blue if bm.notes.color[i] else is_red
    t = float(t_notes[i])
    with Chromium(width=1200, height=860) as b:
        open_page(b, page)
        at = b.evaluate(f"window.pspViewer.noteScreen({i}, {t - 0.15})")
        colours = [pixel_at(b, s, at) for s in (t - 1.5, t - 0.15)]
        assert [is_colour(c) for c in colours] == [False, True], colours
        b.evaluate(f"window.pspViewer.seek({t + 0.01})")
        assert f"note {i} (" in state(b)["status"] and "-> miss (the game: miss)" in state(b)["status"]
        # a good cut's points as TorchSaber rated them: a lone note (nothing else due at its time)
        j = next(
            k
            for k in range(i + 1, len(t_notes))
            if res.outcome[k] == 0 and (np.abs(t_notes - t_notes[k]) < 1e-3).sum() == 1
        )
        b.evaluate(f"window.pspViewer.seek({t_notes[j] + 0.001})")
        pre, post = round(70 * res.pre[j]), round(30 * res.post[j])
        assert f"note {j} (" in state(b)["status"]
        assert f"-> good: pre {pre}/70, post {post}/30, accuracy " in state(b)["status"]


# ---------- psp playtest --viewer ----------


def test_playtest_viewer_shows_weakest_middle_strongest_and_the_report_links_it(tmp_path):

    from reports.playtest import playtest_report
    from reports.tree import Paragraph
    from reports.viewer.playtest import write_playtest_viewer

    bm = load_beatmap(write_map(tmp_path / "map"))
    skill = {"a0": 0.9, "a1": 0.1, "a2": 0.5, "a3": 0.3, "a4": 0.7}
    data = playtest_case(bm, skill, [4, 0, 2, 1, 3], score=0.0, plays=True)
    page = write_playtest_viewer(data, {"html": tmp_path / "playtest-m.html", "pdf": tmp_path / "playtest-m.pdf"})
    assert page == tmp_path / "playtest-m-viewer.html"
    payload = json.loads(re.search(r'id="psp-data">(.*?)</script>', page.read_text(), re.S).group(1))
    labels = [p["label"] for p in payload["plays"]]
    assert [s.split(" (")[0] for s in labels] == ["weakest: a1", "middle: a2", "strongest: a0"]
    assert all(p["n_miss"] == len(bm.notes) for p in payload["plays"])
    data.viewer = page.name
    texts = [b.text for s in playtest_report(data).sections for b in s.blocks if isinstance(b, Paragraph)]
    assert any("playtest-m-viewer.html#t=" in t for t in texts)
    data.viewer, data.trajectories = "", {}
    assert not any(
        "viewer" in t
        for s in playtest_report(data).sections
        for t in [b.text for b in s.blocks if isinstance(b, Paragraph)]
    )
    with pytest.raises(PspError, match="no trajectories"):
        write_playtest_viewer(data, {"html": tmp_path / "other.html"})
    assert not (tmp_path / "other-viewer.html").exists()
    from psp.cli import build_parser

    args = build_parser().parse_args(["playtest", "--workspace", "WS", "--map", "M", "--viewer"])
    assert args.viewer is True
