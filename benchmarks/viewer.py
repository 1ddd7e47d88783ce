"""The replay viewer's file sizes, build times and load times (reports.viewer, ``psp view``).

    .venv/bin/python benchmarks/viewer.py [--screenshots benchmarks/screenshots] [--repeats 3]

Cases: King For A Day ExpertPlus (233 s, 1330 notes, 30 bombs; the 4-minute map of the issue's 5 MB budget)
with 1, 2 and 3 plays (its one replay, relabelled: the same size as three different plays), Bang Normal (348
walls) with 1 play, and the synthetic map of tests/viewer_cases.py (every object kind) with 2 plays. Prints per
case: plays, HTML size, build seconds (TorchSaber + placement samples + packing), and, with Chromium, the
load time (navigation start → data decoded and first frame drawn, ``pspViewer.loadMs``), the viewer
script's own part of it (JSON parse, base64 decode, first frame: ``pspViewer.initMs``) and the mean time to
draw one frame (30 seeks, paused). Needs the shared real data (PSP_REAL_DATA or ../shared/data) for the real maps.
"""

from __future__ import annotations

import argparse
import base64
import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from generator.beatmap import load_beatmap  # noqa: E402
from generator.replay import load_recording  # noqa: E402
from reports.render.browser import Chromium, find_chromium  # noqa: E402
from reports.viewer import ViewerPlay, write_viewer  # noqa: E402
from tests.viewer_cases import MISS_NOTE_TIME, cutting_play, standing_play, write_map  # noqa: E402


def data_dir() -> Path:
    env = os.environ.get("PSP_REAL_DATA")
    return Path(env) if env else (ROOT / ".." / "shared" / "data").resolve()


def cases(tmp: Path):
    """(name, beatmap, plays, screenshot fragment) per case."""
    out = []
    data = data_dir()
    if (data / "README.md").exists():
        rec = load_recording(data / "replays" / "king-for-a-day-expertplus.bsor")
        kfad = load_beatmap(data / "maps" / "king-for-a-day", "ExpertPlus", "Standard")
        for n in (1, 2, 3):
            plays = [ViewerPlay(f"player-c #{k + 1}" if n > 1 else "player-c", rec) for k in range(n)]
            shot = {1: "", 2: None, 3: "#compare=1&side"}[n]  # None: no screenshot (x3 shows the same)
            out.append((f"king-for-a-day-x{n}", kfad, plays, shot))
        bang = load_beatmap(data / "maps" / "bang", "Normal", "Standard")
        bang_rec = load_recording(data / "replays" / "bang-normal.bsor")
        out.append(("bang-normal", bang, [ViewerPlay("player-a", bang_rec)], "#t=22.8"))
    else:
        print(f"(no real data at {data}: synthetic case only)", file=sys.stderr)
    syn = load_beatmap(write_map(tmp / "synthetic-map"))
    out.append(
        (
            "synthetic",
            syn,
            [
                ViewerPlay("standing", standing_play()),
                ViewerPlay("cutting", cutting_play(head_x=0.4, sway=0.1, hands_x=1.5, source="cutting")),
            ],
            f"#t={MISS_NOTE_TIME + 0.1}&compare=1",
        )
    )
    return out


def browser_times(browser: Chromium, page: Path, repeats: int) -> tuple[float, float, float]:
    """(median load ms, median init ms, mean ms per drawn frame) over ``repeats`` loads."""
    loads, inits = [], []
    for _ in range(repeats):
        browser.check(page)
        loads.append(float(browser.evaluate("window.pspViewer.loadMs")))
        inits.append(float(browser.evaluate("window.pspViewer.initMs")))
    frame = browser.evaluate(
        "(() => { window.pspViewer.pause(); const t0 = performance.now();"
        " for (let k = 0; k < 30; k++) window.pspViewer.seek(60 + k * 0.1);"
        " return (performance.now() - t0) / 30; })()"
    )
    return sorted(loads)[len(loads) // 2], sorted(inits)[len(inits) // 2], float(frame)


def screenshot(browser: Chromium, page: Path, fragment: str, out: Path) -> None:
    browser.call("Page.navigate", session=True, url="about:blank")  # else a new #fragment loads nothing
    browser.wait_event("Page.loadEventFired")
    browser.check(page.resolve().as_uri() + fragment)
    if "t=" not in fragment:  # just after the first miss's note time: its MISS mark and the status line
        browser.evaluate(
            "(() => { const f = window.pspViewer.failures().find(f => f.kind === 'miss');"
            " if (f) window.pspViewer.seek(f.t + 0.06); })()"
        )
    shot = browser.call("Page.captureScreenshot", session=True, format="png")["data"]
    out.write_bytes(base64.b64decode(shot))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--screenshots", type=Path, default=None, help="save a screenshot per case into this folder")
    ap.add_argument("--repeats", type=int, default=3, help="page loads per case (median reported)")
    args = ap.parse_args()
    browser = find_chromium()
    with tempfile.TemporaryDirectory(prefix="psp-viewer-bench-") as tmpdir:
        tmp = Path(tmpdir)
        rows = []
        for name, bm, plays, fragment in cases(tmp):
            t0 = time.perf_counter()
            page = write_viewer(tmp / f"{name}.html", bm, plays)
            rows.append([name, len(plays), page.stat().st_size / 1e6, time.perf_counter() - t0, page, fragment])
        print(f"{'case':<20} {'plays':>5} {'MB':>6} {'build s':>8} {'load ms':>8} {'init ms':>8} {'frame ms':>9}")
        with Chromium(width=1280, height=900) if browser else _NoBrowser() as b:
            if browser:
                b.check(rows[-1][4])  # warm-up: the browser's first page load is not the viewer's
            for name, n, mb, secs, page, fragment in rows:
                load, init, frame = browser_times(b, page, args.repeats) if browser else (float("nan"),) * 3
                print(f"{name:<20} {n:>5} {mb:>6.2f} {secs:>8.1f} {load:>8.0f} {init:>8.0f} {frame:>9.1f}")
                if browser and args.screenshots and fragment is not None:
                    args.screenshots.mkdir(parents=True, exist_ok=True)
                    screenshot(b, page, fragment, args.screenshots / f"viewer-{name}.png")
            if browser and args.screenshots:  # the synthetic map's good cut; its arc and wall, its chain, orbited
                for frag, cam, tag in (
                    ("#play=1&t=5.99", "0, 0.3, 6.5", "good-cut"),
                    ("#t=8.4", "0.55, 0.45, 7.5", "arc-wall"),
                    ("#t=11.4", "-0.5, 0.45, 7.5", "chain"),
                ):
                    screenshot(b, rows[-1][4], frag, args.screenshots / f"viewer-synthetic-{tag}.png")
                    b.evaluate(f"window.pspViewer.setCamera({cam})")
                    shot = b.call("Page.captureScreenshot", session=True, format="png")["data"]
                    (args.screenshots / f"viewer-synthetic-{tag}.png").write_bytes(base64.b64decode(shot))
    if not browser:
        print("(no chromium: load times not measured)", file=sys.stderr)
    return 0


class _NoBrowser:
    def __enter__(self):
        return None

    def __exit__(self, *exc):
        return False


if __name__ == "__main__":
    sys.exit(main())
