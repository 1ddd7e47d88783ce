"""``psp generate``: synthetic scores for the grid — Robo-Saber rollouts (K), physics-tracked plays (P) or the
world's oracle.

Thin: parses the flags into a :class:`psp.generate.GenerateRequest`, makes the one library call
:func:`psp.generate.generate` (the registered source the request names plans, runs and writes its rows) and
prints its result.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from generator.errors import TableError
from generator.rollout.selection import DEFAULT_SELECTION
from psp.generate import GenerateRequest, generate
from psp.sources.registry import generated
from psp.workspace import Workspace

EPILOG = """examples:
  psp generate --workspace WS --synthetic K                      N ∪ R, 5 exemplars, 32 candidates a chunk,
                                                                 skill-matched selection (the FM's rows)
  psp generate --workspace WS --synthetic K --selection best     ... the paper's rule: the best candidate
  psp generate --workspace WS --synthetic K --n-ref 0,1,5        rows for three exemplar counts side by side
  psp generate --workspace WS --synthetic K --grid N --n-traj 1,4,16,32 --argmax --selection best --no-trajectories
                                                                 the selection study (the paper's Q2)
  psp generate --workspace WS --synthetic K --grid N --selection best --elite paper --no-trajectories
                                                                 the paper's Q1 and Q2 protocol: elite held-out
                                                                 players (top 5 % by R score, up to 5), one fixed
                                                                 exemplar set each, on the most-played maps of
                                                                 each level, N_ref 0, 1, 5, best of 32 and argmax
  psp generate --workspace WS --synthetic K --grid N --selection best --exemplar-choice similar
                                                                 exemplars from the player's maps most like the
                                                                 target (rows exemplars similar, beside own)
  psp generate --workspace WS --synthetic K --grid N --elite     psp's extra Q1: one elite training player's
                                                                 exemplars per N map
  psp generate --workspace WS --synthetic oracle                 world only: a perfect player model (diagnostic)
  psp generate --workspace WS --synthetic K --agents-per-map 8   also 8 population agents on every grid map
                                                                 (psp fit's agents-only configuration K-agents)
  psp generate --workspace WS --synthetic K --experts 3          also 3 expert reference players (seeded) on
                                                                 every grid map, trajectories kept: ...
  psp generate --workspace WS --synthetic P --from K             ... tracked by the MuJoCo body: the paper's P
                                                                 rows (psp fit --synthetic K,P,KP uses them)
  psp generate --workspace WS --synthetic P --from K --physics pairs
                                                                 each grid pair's own K rollout tracked instead
  psp generate --workspace WS --synthetic P --from human         world plays of 3 experts: a physics diagnostic
                                                                 (the world's true traits; no fit uses it)
  psp generate --workspace WS --synthetic K --backend ray --address HEAD:6379
                                                                 shards as Ray tasks on a cluster (psp[ray])
  psp generate --workspace LB --generator WORLD --agents-per-map 8
                                                                 a leaderboard (no motion): WORLD's player model
                                                                 and its 8-agent panel play every map of LB; the
                                                                 link is kept in LB's manifest for recommend and
                                                                 playtest (psp fit --split maps --synthetic K-agents)
  psp generate --workspace LB --generator WORLD --synthetic oracle --agents-per-map 8 --top-agents 2
                                                                 the same panel moved by WORLD's own motion model
                                                                 (not the learned one), its last 2 agents WORLD's
                                                                 strongest players: rows for psp fit --split maps
                                                                 --synthetic oracle-agents
  psp generate --workspace WS --synthetic oracle --workers 2     the oracle's shards in 2 local processes
  psp generate --workspace WS --synthetic oracle --backend ray   ... or on a local Ray instance

Needs a player model trained on this workspace (psp train-generator) and its paper split (WS/splits/paper), or
--generator DONOR_WS: the donor's model (checked against the donor's own world and split) and its agent panel
(the donor's skill strata and exemplars) play every map here, rows player_id donor:<id>; this workspace's own
players have no exemplars there, so no own-player rows are made.
Jobs run in shards under WS/synthetic/K.runs/<plan>/: a killed run continues where it stopped when rerun
with the same arguments, and loses no finished row. Finished rows are merged into WS/synthetic/K.csv
(player_id,map_id,score,source,n_ref,n_traj,selection,exemplars,seed); a row of the same pair, variant and seed
is replaced, never duplicated. Rows of another --seed stand beside them, and psp fit and psp report average a
pair's rows: each seed adds a rollout with fresh exemplars and draws (the demo averages two). `psp fit --synthetic K`
uses the n_ref 5, 32-candidate, own-exemplar rows, the skill-matched ones where there are any, else the best-of-32
ones (psp fit --selection chooses).
P: WS/synthetic/P.runs/<plan>/ shards (one process each, kept on rerun) → P.csv, the latest plan's rows.
The oracle's shards go to WS/synthetic/oracle.runs/<plan>/ (resumed the same way); its rows are the same
whatever --backend and --workers.
"""


def _ints(text: str, flag: str) -> tuple[int, ...]:
    try:
        vals = tuple(int(x) for x in text.split(",") if x.strip())
    except ValueError:
        raise TableError(f"expected comma-separated integers, got {text!r}", field=flag) from None
    if not vals:
        raise TableError("expected at least one value", field=flag)
    return vals


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "generate",
        help="synthetic scores for the grid: Robo-Saber rollouts (K), physics-tracked plays (P) or the oracle",
        description="Roll out the trained player model for every pair of the grid (held-out "
        "players x held-out maps) and score the motion with TorchSaber.",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--workspace", type=Path, required=True, help="workspace with a world, a split and a trained model")
    p.add_argument(
        "--synthetic",
        default="K",
        choices=generated(),
        help="K: Robo-Saber rollouts; P: physics-tracked plays (MuJoCo body, rescored); oracle: the "
        "world's own motion model (diagnostic). Default K",
    )
    _physics_flags(p)
    _executor_flags(p)
    _rollout_flags(p)
    _panel_flags(p)
    p.add_argument("--json", action="store_true", help="print the result as JSON on stdout")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def _physics_flags(p) -> None:
    p.add_argument(
        "--from",
        dest="origin",
        default=None,
        choices=("human", "K"),
        help="P only: whose motion the body tracks: the K rollouts' trajectories kept in "
        "WS/synthetic/K.runs (default when WS has K rows; --physics paper: the expert panel's, "
        "from --synthetic K --experts 3) or the world's plays (human; a diagnostic with "
        "--physics paper)",
    )
    p.add_argument(
        "--physics",
        default="paper",
        choices=("paper", "pairs"),
        help="P only: paper = 3 seeded expert reference players on every grid map (default; --from "
        "K: the panel K.json records); pairs = every grid pair by its own player",
    )


def _executor_flags(p) -> None:
    p.add_argument(
        "--workers",
        type=int,
        default=None,
        help="shards run at once, one process each (default: 1 for K and oracle, 2 for P); with "
        "--backend ray and no --address, the CPUs of the local Ray instance",
    )
    p.add_argument(
        "--backend",
        default="local",
        choices=("local", "ray"),
        help="where shards run (K, P and oracle): local processes (default) or Ray (pip install 'psp[ray]')",
    )
    p.add_argument(
        "--address",
        default=None,
        help="with --backend ray: a running Ray cluster (host:port, ray://host:port or auto); "
        "without it a local Ray instance is started",
    )
    p.add_argument(
        "--shard-size",
        type=int,
        default=48,
        help="jobs per shard, stepped together (default 48); oracle: at least this many pairs, in "
        "whole batches of one map",
    )
    p.add_argument("--max-jobs", type=int, default=None, help="stop after this many jobs (resume later)")


def _rollout_flags(p) -> None:
    p.add_argument("--grid", default="N,R", help="which pairs: N (test), R (train) or N,R (default)")
    p.add_argument("--n-ref", default="5", help="exemplar counts, comma-separated (default 5)")
    p.add_argument("--n-traj", default="32", help="candidates per chunk, comma-separated (default 32)")
    p.add_argument(
        "--selection",
        default=DEFAULT_SELECTION,
        help="which candidate each chunk keeps, comma-separated: skill = the one at the player's skill "
        "quantile among the candidates ordered by TorchSaber reward (the quantile: the exemplar "
        "plays' mean percentile on their maps; default, the FM's rows), best = the highest "
        "reward (the paper's rule)",
    )
    p.add_argument("--argmax", action="store_true", help="also roll out the argmax variant (no sampling)")
    p.add_argument(
        "--elite",
        nargs="?",
        const="n",
        default=None,
        metavar="WHICH",
        help="also elite-exemplar jobs, comma-separated: paper = the paper's Q1/Q2 protocol (the top 5 %% of "
        "held-out players by mean R score, up to 5 of them, each with one fixed exemplar set, on the most-played "
        "maps of each difficulty — the paper's 100 a level scaled to the world — at N_ref 0, 1, 5, best of the "
        "largest --n-traj and argmax; psp report's Q1 and Q2 headlines); n (a bare --elite) = psp's extra: "
        "one job per N map with an elite training player's exemplars",
    )
    p.add_argument(
        "--exemplar-choice",
        default="random",
        choices=("random", "similar"),
        help="K only: how a pair's n_ref exemplar plays are chosen from the player's plays on other maps: "
        "random (default; rows exemplars own) or similar = those on the maps most like the target by note "
        "density and peak density (rows exemplars similar, keyed apart; psp fit never takes them)",
    )
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument("--device", default="cpu", help="cpu or cuda (default cpu)")
    p.add_argument(
        "--no-trajectories",
        dest="trajectories",
        action="store_false",
        help="do not keep the chosen keyframes in the shards (scores only)",
    )
    p.add_argument(
        "--preset", choices=("micro", "cpu", "paper"), default=None, help="refuse a checkpoint of another preset"
    )


def _panel_flags(p) -> None:
    p.add_argument(
        "--agents-per-map",
        type=int,
        default=0,
        metavar="A",
        help="also play a fixed panel of A population agents (main players, one per skill stratum, "
        "drawn for --seed) on every grid map; rows flagged exemplars=agent (default 0)",
    )
    p.add_argument(
        "--top-agents",
        type=int,
        default=0,
        metavar="T",
        help="with --agents-per-map: the panel's last T agents are the population's T strongest players (by "
        "mean score) instead of draws from the top strata (default 0)",
    )
    p.add_argument(
        "--experts",
        type=int,
        default=0,
        metavar="E",
        help="K only: also roll out E expert reference players (top 5 %% of main players by mean "
        "score, drawn for --seed; the paper's P plan uses 3) on every grid map, for --synthetic P "
        "--from K; rows flagged exemplars=expert (default 0)",
    )
    p.add_argument(
        "--generator",
        type=Path,
        default=None,
        metavar="DONOR_WS",
        help="use the player model and agent panel of another workspace (a world) on this workspace's maps — "
        "for a leaderboard without motion; needs --agents-per-map; K: recorded in the manifest (default: the "
        "recorded donor, else this workspace's own model); oracle: the donor world's own motion model moves "
        "the panel instead",
    )


ELITE_CHOICES = ("n", "paper")


def _elite(text: str | None) -> set[str]:
    """The elite plans a --elite value names (none without the flag)."""
    if text is None:
        return set()
    vals = {x.strip() for x in text.split(",") if x.strip()}
    bad = sorted(vals - set(ELITE_CHOICES))
    if bad or not vals:
        raise TableError(f"unknown --elite {','.join(bad) or '(empty)'}; expected n, paper or n,paper", field="--elite")
    return vals


def request(args) -> GenerateRequest:
    """The request of the parsed flags."""
    elite = _elite(args.elite)
    return GenerateRequest(
        source=args.synthetic,
        grid=tuple(g.strip() for g in args.grid.split(",") if g.strip()),
        n_ref=_ints(args.n_ref, "--n-ref"),
        n_traj=_ints(args.n_traj, "--n-traj"),
        selection=tuple(x.strip() for x in args.selection.split(",") if x.strip()),
        argmax=args.argmax,
        elite="n" in elite,
        elite_paper="paper" in elite,
        seed=args.seed,
        device=args.device,
        shard_size=args.shard_size,
        trajectories=args.trajectories,
        preset=args.preset,
        max_jobs=args.max_jobs,
        agents_per_map=args.agents_per_map,
        top_agents=args.top_agents,
        backend=args.backend,
        workers=args.workers,
        address=args.address,
        experts=args.experts,
        generator=None if args.generator is None else str(args.generator),
        origin=args.origin,
        physics=args.physics,
        exemplar_choice=args.exemplar_choice,
    )


def run(args) -> int:
    """The command: one request, one library call, its result printed."""
    res = generate(Workspace.at(args.workspace), request(args), progress=not args.quiet)
    if args.json:
        print(json.dumps(res, indent=2))
    else:
        _print_result(res)
    print(f"wrote {res['output']}", file=sys.stderr)
    return 0


def _print_result(res: dict) -> None:
    """A result in words: jobs, time and rows; a donor's model; rows kept or dropped; the summary per variant
    (a tracked table's: its mean score and hand error)."""
    summary = res["summary"]
    if summary and "hand_cm" in summary[0]:
        s = summary[0]
        print(
            f"{res['source']}: {res['jobs']} jobs ({res['shards_run']} shards run now) in {res['seconds']} s; "
            f"{res['output']} holds {res['rows']} rows, mean score {s['mean']:.3f}, mean hand error "
            f"{s['hand_cm']:.1f} cm"
        )
        return
    print(f"{res['source']}: {res['jobs']} jobs in {res['seconds']} s; {res['output']} now holds {res['rows']} rows")
    if res.get("motion") == "world":
        print(
            f"  the world's own motion model of {res['donor']['workspace']} (world {res['donor']['world']}): "
            f"{res['agents']} agents on {res['maps']} maps ({res['shards_run']} shards run now)"
        )
    elif res.get("donor"):
        print(
            f"  player model of {res['donor']['workspace']} (checkpoint {res['donor']['checkpoint']}): "
            f"{res['agents']} agents on {res['maps']} maps"
            + ("" if res.get("linked") else " (no manifest here: the link was not recorded)")
        )
    if res.get("q1_paper"):
        print(f"  {res['q1_paper']}")
    if res.get("already_made"):
        print(f"  ({res['already_made']} jobs of the plan were already in K.csv, made by this model)")
    if res.get("remade"):
        print("  (the checkpoint changed: rows of the earlier model were dropped)")
    for s in summary:
        label = ", ".join(f"{k} {s[k]}" for k in ("exemplars", "selection", "n_traj", "n_ref") if k in s)
        print(f"  {label + ': ' if label else ''}{s['count']} rows, mean score {s['mean']:.3f}")
