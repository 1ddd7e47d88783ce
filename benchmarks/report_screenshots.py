"""Screenshots of the HTML report (Chromium, headless) and of PDF page 1 (pdftoppm) for a reviewer.

    .venv/bin/python benchmarks/report_screenshots.py [--workspace WS] [--out benchmarks/out]

Without --workspace it builds the made-up sample workspace (reports.sample) in a temp folder. Writes
report.html/.pdf, report-top.png (first screen), report-full.png (whole page), pdf-page1.png and
player report screenshots, then prints timings (taken on a shared 2-core machine under load).
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pandas as pd

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from reports.build import write_player_report, write_report  # noqa: E402
from reports.render.browser import Chromium, find_chromium  # noqa: E402
from reports.sample import write_sample_workspace  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--workspace", default=None)
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "out"))
    ap.add_argument("--bootstrap", type=int, default=500)
    ap.add_argument(
        "--player",
        default=None,
        help="player for the player report (default: the sample's p0003, or a workspace's most active player)",
    )
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    ws = Path(args.workspace) if args.workspace else write_sample_workspace(Path(tempfile.mkdtemp()) / "sample-ws")
    if args.player is None:
        human = ws / "scores" / "human.csv"
        args.player = (
            pd.read_csv(human, usecols=["player_id"])["player_id"].value_counts().index[0]
            if args.workspace and human.exists()
            else "p0003"
        )
    t0 = time.perf_counter()
    paths = write_report(ws, n_boot=args.bootstrap, out=out / "report.html")
    t_report = time.perf_counter() - t0
    t0 = time.perf_counter()
    ppaths = write_player_report(ws, args.player, band=(0.6, 0.8), out=out / f"player-{args.player}.html")
    t_player = time.perf_counter() - t0
    print(
        f"report: {t_report:.1f} s (B={args.bootstrap}); player report: {t_player:.1f} s "
        f"[2-core shared machine, under load]"
    )
    for p in [*paths.values(), *ppaths.values()]:
        print(f"  {p.name}: {p.stat().st_size / 1024:.0f} KiB")
    if find_chromium():
        with Chromium(width=1280, height=1000) as browser:
            for name, html in (("report", paths["html"]), (f"player-{args.player}", ppaths["html"])):
                top = browser.check(html, screenshot=True, full_page=False)
                (out / f"{name}-top.png").write_bytes(top.screenshot)
                full = browser.check(html, screenshot=True, full_page=True)
                (out / f"{name}-full.png").write_bytes(full.screenshot)
                ok = sum(i["naturalWidth"] > 0 for i in full.images)
                print(
                    f"  {name}: {ok}/{len(full.images)} images loaded, {len(full.console_errors)} console "
                    f"errors, page height {full.height} px"
                )
    else:
        print("  chromium not found: no HTML screenshots (apt-get install chromium)")
    if shutil.which("pdftoppm"):
        for name, pdf in (("pdf-page1", paths["pdf"]), (f"player-{args.player}-pdf-page1", ppaths["pdf"])):
            subprocess.run(
                ["pdftoppm", "-r", "80", "-png", "-f", "1", "-l", "1", "-singlefile", str(pdf), str(out / name)],
                check=True,
                timeout=120,
            )
        from pypdf import PdfReader

        print(f"  report.pdf: {len(PdfReader(str(paths['pdf'])).pages)} pages")
    else:
        print("  pdftoppm not found: no PDF screenshot (apt-get install poppler-utils)")
    print(f"screenshots in {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
