"""``psp recommend``: rank unplayed maps for a player with uncertainty and an optional score band.

Thin: loads the recommender ensemble written by ``psp fit``, folds in new maps that have synthetic rows,
calls :func:`psp.recommend.recommend` and prints a table or JSON.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import pandas as pd

from generator.errors import TableError, WorkspaceError
from psp.fm import default_device
from psp.recommend import Ensemble, fold_in, map_status, recommend
from psp.tables import DEFAULT_N_REF, load_synthetic
from psp.workspace import Workspace

EPILOG = """examples:
  psp recommend --workspace WS --player p00001
  psp recommend --workspace WS --player p00001 --top 5 --band 0.6,0.8 --json
  psp recommend --workspace WS --player p00001 --maps new-maps/
                 rank brand-new map folders (folder name = map_id); maps without synthetic rows are reported
                 as needing simulation, maps with rows are folded in (their embedding learned, rest frozen)
"""


def register(subparsers) -> None:
    p = subparsers.add_parser("recommend", help="rank unplayed maps for a player",
                              description="Rank the maps a player has not played by predicted score, with the "
                                          "spread over the recommender ensemble and, with --band, the "
                                          "probability that the score lands in the band.", epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--workspace", type=Path, help="workspace (model from WS/fit/recommender)")
    p.add_argument("--model", type=Path, default=None, help="recommender folder (default WS/fit/recommender)")
    p.add_argument("--player", required=True, help="player_id to recommend for")
    p.add_argument("--top", type=int, default=10, help="number of maps (default 10)")
    p.add_argument("--band", default=None, help="LO,HI: also give the probability the score lands in [LO, HI]")
    p.add_argument("--maps", type=Path, default=None, help="folder of map folders to rank (cold start)")
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    p.add_argument("--device", default=None, help="cpu or cuda (default: cuda when available)")
    p.set_defaults(func=run)


def _band(text: str | None):
    if text is None:
        return None
    try:
        lo, hi = (float(v) for v in text.split(","))
    except ValueError:
        raise TableError(f"expected LO,HI (two numbers), got {text!r}", field="--band") from None
    if not (0 <= lo < hi <= 1):
        raise TableError(f"expected 0 <= LO < HI <= 1, got {text!r}", field="--band")
    return lo, hi


def _synthetic_rows(ws: Workspace | None) -> pd.DataFrame | None:
    if ws is None:
        return None
    """The K/P prediction rows (``psp fit``'s selection at n_ref 5; the oracle diagnostic is never used)."""
    frames = [load_synthetic(ws.synthetic_csv(s), s, n_ref=DEFAULT_N_REF).frame for s in ("K", "P")
              if ws.synthetic_csv(s).exists()]
    return pd.concat(frames, ignore_index=True) if frames else None


def run(args) -> int:
    default_device(args.device)
    band = _band(args.band)
    if args.top < 1:
        raise TableError(f"expected --top >= 1, got {args.top}", field="--top")
    ws = Workspace.at(args.workspace) if args.workspace else None
    if args.model is None and ws is None:
        raise WorkspaceError("give --workspace WS or --model DIR", field="--workspace")
    model_dir = args.model or ws.fit_dir / "recommender"
    ens = Ensemble.load(model_dir, device=args.device)
    maps, notes = None, []
    if args.maps is not None:
        if not args.maps.is_dir():
            raise WorkspaceError("not a folder of map folders", file=args.maps)
        folders = sorted(d.name for d in args.maps.iterdir() if d.is_dir())
        if not folders:
            raise WorkspaceError("no map folders inside", file=args.maps)
        synthetic = _synthetic_rows(ws)
        status = map_status(ens, folders, synthetic)
        new = status.loc[status["status"] == "fold_in", "map_id"].tolist()
        if new:
            fold_in(ens, synthetic[synthetic["map_id"].isin(new)])
            notes.append(f"folded in {len(new)} new map(s) from their synthetic rows: {', '.join(new)}")
        need = status.loc[status["status"] == "needs_simulation", "map_id"].tolist()
        for m in need:
            notes.append(f"map {m} has no score rows yet: it needs simulation (run the Robo-Saber generator "
                         f"on it) before it can be predicted")
        maps = status.loc[status["status"] != "needs_simulation", "map_id"].tolist()
        if not maps:
            raise WorkspaceError(f"none of the {len(folders)} map(s) can be predicted yet: they need simulation",
                                 file=args.maps, hint="simulate agents on them so that WS/synthetic/ has rows")
    table = recommend(ens, args.player, top=args.top, band=band, maps=maps)
    if maps is not None:
        played = set(ens.played.loc[ens.played["player_id"] == str(args.player), "map_id"])
        done = [m for m in maps if m in played]
        if done:
            notes.append(f"left out {len(done)} map(s) the player has already played: {', '.join(done)}")
    if args.json:
        recs = [{k: (None if isinstance(v, float) and np.isnan(v) else v) for k, v in row.items()}
                for row in table.to_dict(orient="records")]
        print(json.dumps(dict(player_id=args.player, band=list(band) if band else None, recommendations=recs,
                              notes=notes, needs_simulation=[n.split()[1] for n in notes if "needs simulation" in n]),
                         indent=2))
    else:
        for n in notes:
            print(f"note: {n}", file=sys.stderr)
        head = f"{'rank':>4}  {'map_id':<20} {'predicted':>9} {'± std':>7}"
        if band:
            head += f"  {'P(in ' + args.band + ')':>14}"
        print(f"recommendations for {args.player}")
        print(head)
        for i, row in enumerate(table.itertuples(), 1):
            line = f"{i:>4}  {row.map_id:<20} {row.y_pred:>9.3f} {row.y_std:>7.3f}"
            if band:
                line += f"  {row.p_band:>14.2f}"
            print(line)
        if table.empty:
            print("(no unplayed maps to recommend)")
    return 0
