"""TorchSaber's rules against every shared replay: per-note agreement, failures, swings, and rule checks.

Prints, per shared replay (the four with their maps, and jungle-fury, whose map is not shared: its colour
notes are rebuilt from its note events and its NJS fitted to the recorded note centres,
``calibration.beatmap_from_events`` / ``fit_note_speed``):

* good-cut agreement, failures recorded / simulated, failure recall and precision, swing MAE (points of
  100, notes good in both), for the defaults and for variants of the rules (``--variants``);
* the rule checks of ``docs/TORCHSABER-RULES.md``: the game's smoothed saber speed against each cut's
  recorded ``saberSpeed`` for blade lengths 0.9 / 1.0 / 1.1 m, the recorded direction flags against the
  60° rule, the recorded swing ratings against ours with the blade's bottom at the controller or moved up
  the blade (where the game's blade starts), how far from its arrival depth a note was when the game cut
  it and how far ahead of the head the tips ever got (the contact window's reach), and how late after its
  time (the 0.15 s miss).

With ``--world WS``: how many verdicts of a built world's plays (``--maps`` random maps of workspace WS)
change when the game rules that are off by default are turned on (``cuts.game_rules``).

    .venv/bin/python benchmarks/torchsaber_rules.py [--data ../shared/data] [--variants] [--world WS --maps 20]
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from generator.beatmap import load_beatmap  # noqa: E402
from generator.replay import read_bsor  # noqa: E402
from generator.replay.types import EVENT_GOOD  # noqa: E402
from generator.torchsaber import OUTCOME_GOOD, simulate  # noqa: E402
from generator.torchsaber.calibration import (  # noqa: E402
    beatmap_from_events,
    direction_flag_mismatches,
    fit_note_speed,
    speed_residuals,
    valid_cuts,
)
from generator.torchsaber.cuts import CutConfig, game_rules  # noqa: E402
from generator.torchsaber.events import agreement, recorded_outcomes  # noqa: E402
from generator.torchsaber.placement import Z_ARRIVE  # noqa: E402
from generator.torchsaber.rating import recorded_cut_ratings, recorded_note_centers, swing_agreement  # noqa: E402
from generator.torchsaber.saber import saber_segment  # noqa: E402
from generator.torchsaber.step import SimConfig  # noqa: E402

# replay file stem → (map folder or None when the map is not shared, difficulty)
REPLAYS = {
    "as-it-was-normal": ("as-it-was", "Normal"),
    "bang-normal": ("bang", "Normal"),
    "naughty-little-demon-easy": ("naughty-little-demon", "Easy"),
    "king-for-a-day-expertplus": ("king-for-a-day", "ExpertPlus"),
    "jungle-fury-expertplus": (None, "ExpertPlus"),
}
VARIANTS = {
    "blade from the hilt (blade_start 0, SimSaber's bottom)": dict(blade_start=0.0),
    "blade_start 0.1": dict(blade_start=0.1),
    "blade_start 0.3": dict(blade_start=0.3),
    "note tested one frame stale (note_motion start)": dict(note_motion="start"),
    "bad-cut cube 0.35 m": dict(bad_box=0.35),
    "bad-cut cube 0.45 m": dict(bad_box=0.45),
    "9 keypoints": dict(keypoints=9),
    "17 keypoints": dict(keypoints=17),
    "all game rules (game_rules: speed gate, along-z rule)": dict(gate_speed=True, z_dominance=10.0),
}


def load(data: Path, stem: str):
    """(beatmap, recording, note: how the map was had)."""
    folder, diff = REPLAYS[stem]
    rec = read_bsor(data / "replays" / f"{stem}.bsor")
    if folder is not None:
        return load_beatmap(data / "maps" / folder, diff), rec, "map"
    njs = fit_note_speed(rec)
    return beatmap_from_events(rec, njs), rec, f"notes rebuilt from events, NJS fitted {njs:.2f}"


def figures(bm, rec, cut: CutConfig) -> dict:
    res = simulate(bm, rec, device="cpu", config=SimConfig(cut=cut))
    rec_out, m = recorded_outcomes(bm, rec.events)
    a = agreement(res.outcome, rec_out)
    both = (rec_out == OUTCOME_GOOD) & (res.outcome == OUTCOME_GOOD)
    ev = rec.events
    ours = 70 * res.pre[both] + 30 * res.post[both]
    game = 70 * np.clip(ev.pre[m[both]], 0, 1) + 30 * np.clip(ev.post[m[both]], 0, 1)
    a["swing_mae"] = float(np.abs(ours - game).mean()) if both.any() else float("nan")
    return a


def row(name: str, a: dict) -> str:
    def f(x):
        return "–" if x != x else f"{x:.2f}"

    return (
        f"  {name:<58} agreement {100 * a['good_agreement']:7.3f} %  failures {a['failures_recorded']:3d} / "
        f"{a['failures_predicted']:3d}  recall {f(a['recall'])}  precision {f(a['precision'])}  "
        f"swing MAE {a['swing_mae']:.3f}"
    )


def speed_check(rec) -> str:
    parts = []
    for length in (0.9, 1.0, 1.1):
        e = speed_residuals(rec, length)
        parts.append(f"L={length}: {np.abs(e).mean():.3f}" if e.size else f"L={length}: –")
    sp = rec.events.saber_speed[valid_cuts(rec)]
    sp = sp[(sp >= 0) & (sp <= 100)]
    low = f"{sp.min():.1f}" if sp.size else "–"
    return (
        f"recorded saberSpeed vs the game's smoothed speed, MAE m/s {', '.join(parts)} (n {sp.size}, "
        f"min recorded {low} m/s)"
    )


def direction_check(rec) -> str:
    ev = rec.events
    idx = valid_cuts(rec)
    arrow = idx[np.asarray(ev.extra["cut_direction"])[idx] != 8]
    dev = np.abs(np.asarray(ev.extra["cut_dir_deviation"], np.float64)[arrow])
    ok = np.asarray(ev.extra["direction_ok"], bool)[arrow]
    mis, n = direction_flag_mismatches(rec, CutConfig().direction_tolerance)
    hi = f"{dev[ok].max():.1f}°" if ok.any() else "–"
    lo = f"{dev[~ok].min():.1f}°" if (~ok).any() else "–"
    return (
        f"direction flags vs |deviation| < 60°: {mis} mismatches of {n} arrow cuts (max |dev| of OK {hi}, "
        f"min of not OK {lo})"
    )


def bottom_check(rec) -> str:
    mae = [swing_agreement(recorded_cut_ratings(rec, bottom=b))["mae"] for b in (0.0, 0.1, 0.2)]
    return (
        "recorded swing ratings vs ours with the blade's bottom at 0 / 0.1 / 0.2 of the blade: MAE "
        + " / ".join(f"{m:.4f}" for m in mae)
        + " points"
    )


def window_check(rec) -> str:
    ev = rec.events
    cfg = CutConfig()
    idx = valid_cuts(rec)
    cz = recorded_note_centers(ev)[idx[ev.event_type[idx] == EVENT_GOOD], 2]
    late = (ev.event_time - ev.spawn_time)[idx]
    head_z = torch.as_tensor(np.asarray(rec.poses[:, 0, 2], np.float64))
    tip_ahead = max(
        float((saber_segment(torch.as_tensor(np.asarray(rec.poses[:, d], np.float64)))[1][:, 2] - head_z).max())
        for d in (1, 2)
    )
    near_face = Z_ARRIVE + cfg.reach + cfg.good_box_z - cfg.good_box[2] / 2
    return (
        f"note centre at a good cut: z − Z_ARRIVE max {cz.max() - Z_ARRIVE:+.2f} m (reach {cfg.reach} m: a "
        f"note that far out has its box's near face about {near_face:.2f} m ahead of the head, the tips "
        f"reached at most {tip_ahead:.2f} m ahead); cut up to {late.max():.3f} s after the note's time "
        f"(miss at {cfg.after} s)"
    )


def rule_checks(loaded: dict) -> None:
    print("\nRule checks on the recordings:")
    for stem, (_, rec, _) in loaded.items():
        print(f"  {stem}: {speed_check(rec)}")
        for check in (direction_check, bottom_check, window_check):
            print(f"    {check(rec)}")


def world_check(workspace: Path, n_maps: int, seed: int = 0) -> None:
    """Verdict changes on a world's stored plays: defaults vs ``game_rules()``."""
    from generator.torchsaber.simulate import simulate_batch
    from generator.world.store import WorldReader
    from psp.workspace import Workspace

    wr = WorldReader.open(Workspace(workspace).world_paths())
    table = wr.play_table()
    maps = wr.maps["map_id"].to_numpy()
    pick = np.random.default_rng(seed).choice(len(maps), size=min(n_maps, len(maps)), replace=False)
    n = changed = flipped = plays = 0
    worst = 0.0
    for m in maps[pick]:
        pids = table.loc[table.map_id == m, "player_id"].tolist()
        if not pids:
            continue
        bm = wr.beatmap(m)
        poses, times, heights = wr.map_trajectories(m, pids, bm)
        for h in np.unique(heights):
            idx = np.flatnonzero(heights == h)
            runs = [
                simulate_batch(
                    bm,
                    poses[idx],
                    times,
                    float(h),
                    jump_distance=float(bm.jump_distance),
                    device="cpu",
                    config=SimConfig(cut=cut),
                )
                for cut in (CutConfig(), game_rules())
            ]
            for a, b in zip(*runs):
                plays += 1
                n += len(a.outcome)
                changed += int((a.outcome != b.outcome).sum())
                flipped += int(((a.outcome == OUTCOME_GOOD) != (b.outcome == OUTCOME_GOOD)).sum())
                worst = max(worst, abs(a.score - b.score))
    print(
        f"\nWorld {workspace}: {len(pick)} maps, {plays} plays, {n} note-plays: game_rules() changes {changed} "
        f"verdicts ({flipped} between good and not good), map scores by up to {worst:.3f}"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", type=Path, default=Path(os.environ.get("PSP_REAL_DATA", ROOT / ".." / "shared" / "data")))
    ap.add_argument("--variants", action="store_true", help="also the rule variants (slower)")
    ap.add_argument("--world", type=Path, default=None, help="a workspace with a built world (verdict changes)")
    ap.add_argument("--maps", type=int, default=20, help="random maps of the world to score (--world)")
    args = ap.parse_args()
    data = args.data.resolve()
    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores; data {data}")
    t0 = time.perf_counter()
    loaded = {stem: load(data, stem) for stem in REPLAYS}
    for stem, (bm, rec, how) in loaded.items():
        print(f"\n{stem} ({len(bm.notes)} notes; {how}):")
        print(row("defaults", figures(bm, rec, CutConfig())))
        if args.variants:
            for name, kw in VARIANTS.items():
                if not set(kw) <= set(CutConfig.__dataclass_fields__):
                    print(f"  {name:<58} (no such option in this version)")
                    continue
                print(row(name, figures(bm, rec, replace(CutConfig(), **kw))))
    rule_checks(loaded)
    if args.world is not None:
        world_check(args.world, args.maps)
    print(f"\n{time.perf_counter() - t0:.1f} s")


if __name__ == "__main__":
    main()
