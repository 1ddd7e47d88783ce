"""``psp recommend``: rank unplayed maps for a player with uncertainty and an optional score band.

Thin: loads the recommender ensemble written by ``psp fit`` and calls :func:`psp.recommend.recommend`, or for
brand-new map folders (``--maps``) :func:`psp.coldstart.recommend_new_maps`; prints a table or JSON.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from generator.errors import TableError, WorkspaceError
from generator.rollout.selection import selection_words
from psp.coldstart import N_TRAJ, default_band, recommend_new_maps, workspace_selection
from psp.donor import model_home
from psp.fm import default_device
from psp.recommend import Ensemble, check_player, recommend
from psp.workspace import Workspace

EPILOG = """examples:
  psp recommend --workspace WS --player p00001                 rank by P(score in the player's usual band)
  psp recommend --workspace WS --player p00001 --top 5 --band 0.6,0.8 --json
  psp recommend --workspace WS --player p00001 --by score      the highest predicted scores (easiest maps) first
  psp recommend --workspace WS --player p00001 --maps new-maps/ [--band 0.6,0.8] [--json]
                 rank brand-new maps (map folders or BeatSaver zips; every Standard difficulty, or --difficulty)
  psp recommend --workspace LB --player alice --maps new-maps/ --generator WORLD
                 a leaderboard workspace: WORLD's player model and agent panel simulate the new maps (the
                 donor psp generate --generator recorded in LB's manifest is used without the flag)

ranking: maps are ranked by P(score in band), the chance that the player's score lands in the band, under a
Gaussian with the predicted score as mean and the ensemble spread plus the models' residual variance as
variance. Without --band the band is the middle half (25th-75th percentile) of the player's human scores,
widened to at least 0.10: maps where the player should score as they usually do. Ranking by predicted score
(--by score) puts the easiest maps first.

brand-new maps (--maps): the player model plays each map as the player and as every agent of the panel that
`psp generate --agents-per-map A` drew (5 exemplars, 32 candidates per chunk, each chunk keeping the candidate
K.csv's prediction rows keep: skill-matched where it has such rows, else the best; the table names it); the
scores are cached in WS/synthetic/new-maps/ by BeatSaver hash and difficulty, so a second call simulates
nothing. Each map's embedding is then learnt from those rows (fold-in: the rest of the recommender frozen), and
the maps are ranked by P(score in band) as above. The table shows the predicted score ± its uncertainty.
"""


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "recommend",
        help="rank unplayed maps for a player",
        description="Rank the maps a player has not played by the probability that their score "
        "lands in a band (or by predicted score), with the spread over the "
        "recommender ensemble.",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--workspace", type=Path, help="workspace (model from WS/fit/recommender)")
    p.add_argument("--model", type=Path, default=None, help="recommender folder (default WS/fit/recommender)")
    p.add_argument("--player", required=True, help="player_id to recommend for")
    p.add_argument("--top", type=int, default=10, help="number of maps (default 10)")
    p.add_argument(
        "--band",
        default=None,
        help="LO,HI: rank by the probability the score lands in [LO, HI] (default: the middle half of "
        "the player's human scores, at least 0.10 wide)",
    )
    p.add_argument(
        "--by",
        choices=("band", "score"),
        default="band",
        help="band (default): rank by P(score in band); score: by predicted score (easiest first)",
    )
    p.add_argument(
        "--maps",
        type=Path,
        default=None,
        help="brand-new map folders or BeatSaver zips to simulate and rank by P(score in band)",
    )
    p.add_argument("--difficulty", default=None, help="with --maps: only this difficulty of each map")
    p.add_argument("--seed", type=int, default=0, help="with --maps: rollout seed (default 0)")
    p.add_argument(
        "--generator",
        type=Path,
        default=None,
        metavar="DONOR_WS",
        help="with --maps: simulate with this workspace's player model and agent panel (default: the "
        "donor recorded by psp generate --generator, else WS's own model)",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")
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
    if args.maps is not None:
        return _new_maps(args, ws, ens, band)
    check_player(ens, args.player, field="--player")
    band, chosen = _target(args, ws, band)
    table = recommend(ens, args.player, top=args.top, band=band, by=args.by)
    if args.json:
        recs = [
            {k: (None if isinstance(v, float) and np.isnan(v) else v) for k, v in row.items()}
            for row in table.to_dict(orient="records")
        ]
        print(
            json.dumps(
                dict(player_id=args.player, band=list(band) if band else None, ranked_by=args.by, recommendations=recs),
                indent=2,
            )
        )
        return 0
    _print_table(args.player, table, band, chosen, args.by)
    return 0


def _target(args, ws: Workspace | None, band):
    """The band to rank by and how it was chosen: --band, else (ranking by band) the player's usual band."""
    if args.by == "score" or band is not None:
        return band, "given"
    if ws is None:
        raise WorkspaceError(
            "ranking by band needs --band LO,HI, or --workspace WS to take the player's usual band from their scores",
            field="--band",
            hint="or rank by predicted score: --by score",
        )
    return default_band(ws, args.player), "default"


def _print_table(player: str, table, band, chosen: str, by: str) -> None:
    if band is None or by == "score":
        print(f"recommendations for {player}, ranked by predicted score")
    else:
        why = " (default band: the middle half of their scores)" if chosen == "default" else ""
        print(f"recommendations for {player}, ranked by P(score in [{band[0]:.2f}, {band[1]:.2f}]){why}")
    head = f"{'rank':>4}  {'map_id':<20} {'predicted':>9} {'± std':>7}" + (f"  {'P(in band)':>10}" if band else "")
    print(head)
    for i, row in enumerate(table.itertuples(), 1):
        line = f"{i:>4}  {row.map_id:<20} {row.y_pred:>9.3f} {row.y_std:>7.3f}"
        print(line + (f"  {row.p_band:>10.2f}" if band else ""))
    if table.empty:
        print("(no unplayed maps to recommend)")


def _new_maps(args, ws: Workspace | None, ens, band) -> int:
    """Cold start: simulate, fold in and rank the brand-new maps of --maps (psp.coldstart)."""
    from tqdm.auto import tqdm

    if ws is None:
        raise WorkspaceError("--maps needs --workspace WS (its player model simulates the maps)", field="--workspace")
    bars = []  # made at the first rollout: a call that simulates nothing (or fails first) draws no bar

    def tick(done, total):
        if not bars:
            bars.append(tqdm(desc="simulating", unit="job", disable=args.quiet or args.json, total=total))
        bars[0].update(done - bars[0].n)

    res = recommend_new_maps(
        ws,
        args.player,
        args.maps,
        band=band,
        difficulty=args.difficulty,
        seed=args.seed,
        progress=tick,
        ensemble=ens,
        by=args.by,
        generator=args.generator,
    )
    for b in bars:
        b.close()
    res["recommendations"] = res["recommendations"][: args.top]
    if args.json:
        print(json.dumps(res, indent=2))
        return 0
    for n in res["notes"]:
        print(f"note: {n}", file=sys.stderr)
    lo, hi = res["band"]
    order = (
        "predicted score"
        if args.by == "score"
        else f"P(score in [{lo:.2f}, {hi:.2f}])" + ("" if band else " (default band: the middle half of their scores)")
    )
    rule = selection_words(workspace_selection(ws, model_home(ws, args.generator)), N_TRAJ)
    print(
        f"new maps for {res['player_id']}, ranked by {order}; {res['agents']} agents, {res['simulated']} rollouts now "
        f"({rule} candidates a chunk)"
    )
    print(f"{'rank':>4}  {'map_id':<36} {'predicted':>9} {'± std':>7}  {'P(in band)':>10}")
    for i, r in enumerate(res["recommendations"], 1):
        print(f"{i:>4}  {r['map_id']:<36} {r['y_pred']:>9.3f} {r['y_std']:>7.3f}  {r['p_band']:>10.2f}")
    return 0
