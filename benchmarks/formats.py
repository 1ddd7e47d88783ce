"""Read speed of the format readers on the shared real data (maps and replays).

Usage: python benchmarks/formats.py [DATA_DIR]   (default ../shared/data, or $PSP_REAL_DATA)
Prints the best-of-5 wall time per file for map parsing, replay reading, 60 Hz resampling and features.
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

from generator.beatmap import load_beatmap, read_info
from generator.replay import load_recording, pose_features, resample


def best_of(fn, repeats: int = 5) -> tuple[float, object]:
    best, out = float("inf"), None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def main() -> int:
    default = os.environ.get("PSP_REAL_DATA") or str(Path(__file__).resolve().parents[1] / ".." / "shared" / "data")
    root = Path(sys.argv[1] if len(sys.argv) > 1 else default)
    if not (root / "maps").is_dir():
        print(f"no real data at {root}")
        return 1
    print(f"load average: {os.getloadavg()[0]:.2f} (timings taken on a shared 2-core machine)")
    print(f"{'map difficulty':50s} {'notes':>6s} {'ms':>8s}")
    for folder in sorted((root / "maps").iterdir()):
        info = read_info(folder)
        for d in info.difficulties:
            if d.characteristic in ("360Degree", "90Degree"):
                continue
            sec, bm = best_of(lambda: load_beatmap(folder, d.difficulty, d.characteristic))
            print(
                f"{folder.name + ' ' + d.characteristic + ' ' + d.difficulty:50s} {len(bm.notes):6d} {sec * 1e3:8.2f}"
            )
    print(f"\n{'replay':38s} {'frames':>7s} {'read ms':>8s} {'60Hz ms':>8s} {'feat ms':>8s}")
    for path in sorted((root / "replays").iterdir()):
        t_read, rec = best_of(lambda: load_recording(path))
        t_res, rec60 = best_of(lambda: resample(rec, 60.0))
        t_feat, _ = best_of(lambda: pose_features(rec60))
        print(f"{path.name:38s} {rec.n_frames:7d} {t_read * 1e3:8.1f} {t_res * 1e3:8.1f} {t_feat * 1e3:8.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
