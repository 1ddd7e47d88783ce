"""``psp simulate``: score a replay's motion on its map with TorchSaber and compare with the game.

Thin: loads the map (generator.beatmap) and the replay (generator.replay), calls
:func:`generator.torchsaber.simulate`, prints JSON or a summary table.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from generator import replay
from generator.beatmap import load_beatmap
from generator.errors import ReplayError, SimulationError
from generator.torchsaber import simulate
from generator.torchsaber.events import agreement, recorded_outcomes
from generator.torchsaber.explainer import disagreements, explain
from generator.torchsaber.types import OUTCOME_NAMES

EPILOG = """examples:
  psp simulate --map maps/king-for-a-day --replay king-for-a-day-expertplus.bsor
  psp simulate --map maps/bang --replay bang-normal.bsor --difficulty Normal --json > bang.json
  psp simulate --map MAPDIR --replay R.xror --characteristic Standard --device cpu
  psp simulate --map maps/king-for-a-day --replay king-for-a-day-expertplus.bsor --explain --only-disagreements

The difficulty and characteristic default to the replay's. --json prints one object:
  score, n_notes, n_good, n_bad, n_miss, bomb_hits, wall_hits, game_score_estimate, recorded_score,
  notes: [{index, time, x, y, color, direction, outcome, pre, post, swing}, ...] in map order
(score = mean per-note swing share over colour notes, in [0, 1]; pre/post = the game's 70/30 ratings).
--explain prints one line per note after the summary: TorchSaber's verdict and the game's, the saber and
box of the first contact, the tip's angle off the arrow / the tolerance, its speed, the nearest blade to
the centre, the colour saber's gap to the good-cut box, ratings and accuracy points, and the reason
(generator.torchsaber.explainer). With --json each note object gains those fields (verdict, recorded,
agree, saber, box, angle, tolerance, ..., reason); --only-disagreements keeps only the notes where
TorchSaber and the recorded verdict differ (and implies --explain).
"""


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "simulate",
        help="score a replay on its map with TorchSaber",
        description=__doc__,
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--map", required=True, type=Path, help="map folder (Info.dat + difficulty files)")
    p.add_argument("--replay", required=True, type=Path, help="BSOR or XROR replay of that map")
    p.add_argument("--difficulty", default=None, help="difficulty name (default: the replay's)")
    p.add_argument("--characteristic", default=None, help="characteristic (default: the replay's, else Standard)")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of a table")
    p.add_argument("--explain", action="store_true", help="say, for each note, why it got its verdict")
    p.add_argument(
        "--only-disagreements",
        action="store_true",
        help="with --explain: only the notes where TorchSaber and the game's verdict differ",
    )
    p.add_argument("--device", choices=("cpu", "cuda"), default=None, help="default: cuda when available")
    p.set_defaults(func=run)


def _load_replay(path: Path):
    loader = getattr(replay, "load_recording", None)
    if loader is not None:
        return loader(path)
    if path.suffix.lower() == ".bsor":
        return replay.read_bsor(path)
    raise ReplayError("unsupported replay format (expected .bsor or .xror)", file=path)


def _device(name: str | None):
    import torch

    if name == "cuda" and not torch.cuda.is_available():
        raise SimulationError("CUDA was requested but is not available", field="--device", hint="use --device cpu")
    return torch.device(name) if name else None


def result_dict(beatmap, res, recording) -> dict:
    """The JSON object ``psp simulate --json`` prints."""
    n = beatmap.notes
    notes = [
        {
            "index": i,
            "time": round(float(n.time[i]), 6),
            "x": int(n.x[i]),
            "y": int(n.y[i]),
            "color": int(n.color[i]),
            "direction": int(n.direction[i]),
            "outcome": OUTCOME_NAMES[int(res.outcome[i])],
            "pre": round(float(res.pre[i]), 6),
            "post": round(float(res.post[i]), 6),
            "swing": round(float(res.swing[i]), 6),
        }
        for i in range(len(n))
    ]
    return {
        "score": round(float(res.score), 6),
        "n_notes": len(n),
        "n_good": res.n_good,
        "n_bad": res.n_bad,
        "n_miss": res.n_miss,
        "bomb_hits": res.bomb_hits,
        "wall_hits": res.wall_hits,
        "game_score_estimate": int(res.game_score_estimate),
        "recorded_score": None if recording.recorded_score is None else int(recording.recorded_score),
        "notes": notes,
    }


def _table(d: dict, beatmap, recording, agreement: dict | None) -> str:
    rows = [
        (
            "map",
            f"{beatmap.metadata.get('song_name', '') or Path(beatmap.source).parent.name} "
            f"[{beatmap.characteristic} {beatmap.difficulty}]",
        ),
        ("replay", f"{recording.source}  ({recording.n_frames} frames, {recording.rate:.0f} Hz)"),
        ("notes", f"{d['n_notes']}: {d['n_good']} good, {d['n_bad']} bad, {d['n_miss']} miss"),
        ("bombs hit", f"{d['bomb_hits']} of {len(beatmap.bombs)}"),
        ("walls hit", f"{d['wall_hits']} of {len(beatmap.walls)}"),
        ("map score", f"{d['score']:.4f}  (mean swing share over colour notes)"),
        (
            "game score",
            f"{d['game_score_estimate']:,} estimated"
            + (f"  vs {d['recorded_score']:,} recorded" if d["recorded_score"] is not None else ""),
        ),
    ]
    if agreement:
        rows.append(
            (
                "vs the game",
                f"good-cut agreement {agreement['good_agreement']:.1%} over "
                f"{agreement['n']} notes; failures {agreement['failures_recorded']} recorded, "
                f"{agreement['failures_predicted']} simulated",
            )
        )
    w = max(len(k) for k, _ in rows)
    return "\n".join(f"{k:<{w}}  {v}" for k, v in rows)


def _explained(beatmap, recording, args):
    """The explanation table (generator.torchsaber.explainer), only the disagreements if asked."""
    df = explain(beatmap, recording, device=_device(args.device))
    return disagreements(df) if args.only_disagreements else df


def explain_records(df) -> list[dict]:
    """The explanation rows as JSON-ready note objects (NaN and NA as null, floats rounded)."""
    import pandas as pd

    def clean(v):
        if v is None or v is pd.NA or (isinstance(v, float) and not np.isfinite(v)):
            return None
        if isinstance(v, (np.floating, float)):
            return None if not np.isfinite(v) else round(float(v), 6)
        if isinstance(v, (np.integer, np.bool_)):
            return v.item()
        return v

    return [{k: clean(v) for k, v in row.items()} for row in df.astype(object).to_dict("records")]


def explain_lines(df) -> list[str]:
    """One readable line per explained note (a header first)."""
    head = (
        f"{'note':>5} {'time':>8}  {'colour/lane,layer/dir':<22} {'sim':<4} {'game':<4} {'agree':<5} "
        f"{'saber':<5} {'box':<8} {'angle/tol':>9} {'m/s':>5} {'nearest':>12} {'gap':>5} "
        f"{'pre':>4} {'post':>4} {'acc':>3}  reason"
    )
    return [head] + [_line(r) for r in df.itertuples(index=False)]


def _line(r) -> str:
    import pandas as pd

    tol = "any" if np.isnan(r.tolerance) else f"{r.tolerance:.0f}"
    agree = "-" if r.agree is pd.NA else ("yes" if r.agree else "NO")
    rating = f"{r.pre:4.2f} {r.post:4.2f} {r.acc:>3}" if r.verdict == "good" else f"{'-':>4} {'-':>4} {'-':>3}"
    note = f"{r.color} {r.lane},{r.layer} {r.direction}"
    return (
        f"{r.index:>5} {r.time:8.3f}  {note:<22} {r.verdict:<4} {r.recorded or '-':<4} {agree:<5} "
        f"{r.saber or '-':<5} {r.box:<8} {f'{r.angle:.0f}/{tol}':>9} {r.speed:5.1f} "
        f"{f'{r.closest:.2f} {r.closest_saber}':>12} {r.box_gap:5.2f} {rating}  {r.reason}"
    )


def run(args) -> int:
    recording = _load_replay(args.replay)
    meta = recording.metadata or {}
    difficulty = args.difficulty or meta.get("difficulty") or None
    characteristic = args.characteristic or meta.get("mode") or "Standard"
    beatmap = load_beatmap(args.map, difficulty, characteristic)
    res = simulate(beatmap, recording, device=_device(args.device))
    d = result_dict(beatmap, res, recording)
    explained = _explained(beatmap, recording, args) if args.explain or args.only_disagreements else None
    if args.json:
        if explained is not None:
            # the simulate contract's fields win (color/direction stay ints, pre/post 0 unless good)
            d["notes"] = [
                {**d["notes"][e["index"]], **{k: v for k, v in e.items() if k not in d["notes"][0]}}
                for e in explain_records(explained)
            ]
        json.dump(d, sys.stdout)
        sys.stdout.write("\n")
        return 0
    agr = None
    if len(recording.events):
        rec_out, _ = recorded_outcomes(beatmap, recording.events)
        if (rec_out >= 0).any():
            agr = agreement(np.asarray(res.outcome), rec_out)
    print(_table(d, beatmap, recording, agr))
    if explained is not None:
        what = "notes where TorchSaber and the game differ" if args.only_disagreements else "notes"
        print(f"\n{len(explained)} {what}:")
        print("\n".join(explain_lines(explained)))
    return 0
