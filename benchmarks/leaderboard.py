"""Real leaderboards (issue 24): a world exported as a leaderboard, played by a player model from another world.

Steps (each skipped when its output exists, so a killed run continues):

1. two worlds of the same scale and different seeds: A (the "leaderboard") and B (the donor);
2. ``psp train-generator`` on B (``--preset``, ``--minutes`` or ``--steps``);
3. A exported as a leaderboard (psp.leaderboard.export: scores.csv + map folders + per-note outcomes, no motion)
   and ingested (``psp ingest --scores --maps --notes``);
4. ``psp generate --workspace LB --generator B --agents-per-map A``: B's panel on every map of LB, moved by B's
   learned model (K-agents), and ``--synthetic oracle --top-agents T``: the same panel size moved by B's own
   motion model, its last T agents B's strongest (oracle-agents; the process that made A's scores, so an upper
   bound of what a panel can give here, not evidence for real leaderboards);
5. ``psp fit --workspace LB --split maps --synthetic FIT_CONFIGS``: held-out maps; every model of the protocol;
6. MSE ± SE, r and within-map r per model, and the Wilcoxon signed-rank test of per-pair squared errors of
   each panel's FMs against map_features (player bias + a regressor on the map file) and against player_bias.

``--real`` plays B's panel on the real maps of ../shared/data whose replays give a score (4 maps, 4 plays of 2
players): per map the panel's score per skill band beside the replay's TorchSaber score, and the per-note AUROC of
the panel's failure share against the replay's own failures (psp.playtest.match_observed). ``--speed`` times the
panel (8 and 32 agents) on King For A Day ExpertPlus (1 330 notes, 3 min 54 s) with B's model; with
``--speed-baseline OLD`` (a copy made by ``git archive HEAD generator psp reports | tar -x -C OLD``) each size runs in
fresh processes, OLD's code and this tree's alternating, and says whether their rows are the same
(``--speed-threads 1``: one torch thread, as a ``psp generate`` worker plays a leaderboard's panel). ``--elite`` plays
the panel's strongest stratum there with the skill rule and with best-of-N (32, 64) selection. ``--ceiling`` plays
world B's own motion model (its truth, no learned model) with its strongest and median players by latent skill on
real Expert and ExpertPlus maps: the most any panel drawn from that world can show (``--ceiling-population 4000
--ceiling-tail 2``: a drawn population with the world's skill_tail). ``--bands WORLD_WS`` plays that world's
panel on the same maps with ``psp playtest``'s ``--motion model|world`` and ``--top-agents 0|2``.

    .venv/bin/python benchmarks/leaderboard.py --out /tmp/lb-bench                       # small, minutes
    .venv/bin/python benchmarks/leaderboard.py --out /tmp/lb-bench --real --speed --elite
    .venv/bin/python benchmarks/leaderboard.py --out /tmp/lb-bench --skip-fit --speed --speed-agents 8 \\
        --speed-baseline /tmp/base_roll --speed-reps 3                                     # old vs new code
    .venv/bin/python benchmarks/leaderboard.py --out /tmp/lb-tiny --scale tiny --preset cpu --minutes 20 \\
        --agents 8 --n-traj 32                                                           # the issue's scale
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import resource
import subprocess
import sys
import time
import warnings
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
# the package, not benchmarks/generator.py; a --speed-baseline worker runs the code under $PSP_BENCH_CODE instead
sys.path.insert(0, os.environ.get("PSP_BENCH_CODE", str(ROOT)))

import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from reports.metrics import mse_se, pearson_r, within_pearson_r  # noqa: E402
from reports.stats import wilcoxon_paired  # noqa: E402

DATA = ROOT.parent / "shared" / "data"
MODELS = (
    "mean",
    "player_bias",
    "map_features",
    "fm:map_features",
    "fm:K-agents",
    "fm:K-agents+map_features",
    "fm:oracle-agents",
    "fm:oracle-agents+map_features",
)
TESTED = ("fm:K-agents", "fm:K-agents+map_features", "fm:oracle-agents", "fm:oracle-agents+map_features")
# the held-out-maps fit's configurations: the learned panel's (K-agents) and the donor world's motion model's
FIT_CONFIGS = "map_features,K-agents,K-agents+map_features,oracle-agents,oracle-agents+map_features"
REFERENCES = ("map_features", "player_bias")
# the real replays with their maps (shared/data/README.md): folder, difficulty, player, replay file
REAL = (
    ("as-it-was", "Normal", "player-a", "as-it-was-normal.bsor"),
    ("bang", "Normal", "player-a", "bang-normal.bsor"),
    ("naughty-little-demon", "Easy", "player-a", "naughty-little-demon-easy.bsor"),
    ("king-for-a-day", "ExpertPlus", "player-c", "king-for-a-day-expertplus.bsor"),
)
SPEED_MAP = ("king-for-a-day", "ExpertPlus")


def psp(*args: str) -> None:
    """One psp command in this process (its exit status checked), echoed as a shell line."""
    from psp.cli import main

    print("$ psp " + " ".join(args), flush=True)
    t0 = time.perf_counter()
    rc = main(list(args))
    print(f"  ({time.perf_counter() - t0:.0f} s)", flush=True)
    if rc != 0:
        raise SystemExit(f"psp {args[0]} failed with {rc}")


def worlds(out: Path, args) -> tuple[Path, Path]:
    """World A (seed 0, the leaderboard) and world B (seed 1, the donor), of ``--scale`` (micro: ``--songs``,
    ``--players``, ``--plays`` a player)."""
    from generator.world import build_world, preset
    from psp.workspace import Workspace

    over = (
        {}
        if args.scale != "micro"
        else dict(
            n_songs=args.songs,
            n_players=args.players,
            plays_per_player_median=float(args.plays),
            max_plays_per_player=3 * args.plays,
        )
    )
    cfg = preset(args.scale, **over)
    paths = []
    for name, seed in (("world-a", 0), ("world-b", 1)):
        ws = Workspace.at(out / name)
        if not ws.manifest.exists() or not ws.read_manifest().get("complete"):
            t0 = time.perf_counter()
            build_world(cfg, seed, ws.world_paths(), workers=1, progress=False)
            print(f"built {ws.root} ({args.scale}, seed {seed}) in {time.perf_counter() - t0:.0f} s", flush=True)
        paths.append(ws.root)
    return paths[0], paths[1]


def donor(b: Path, args) -> None:
    if not (b / "generator" / "checkpoint.pt").exists():
        psp(
            "train-generator",
            "--workspace",
            str(b),
            "--preset",
            args.preset,
            *(("--steps", str(args.steps)) if args.steps else ("--minutes", str(args.minutes))),
            "--workers",
            "1",
            "--quiet",
        )


def leaderboard(a: Path, out: Path) -> Path:
    """World A exported as a leaderboard (scores, map folders, per-note outcomes) and ingested."""
    from psp.leaderboard.export import export_leaderboard

    lb = out / "lb"
    if (lb / "manifest.json").exists():
        return lb
    exp = out / "export"
    e = export_leaderboard(a, exp, seed=0) if not (exp / "scores.csv").exists() else None
    notes = exp / "notes.csv"
    print(
        f"exported {a} as a leaderboard: {e.n_plays if e else '?'} plays, {e.n_maps if e else '?'} maps, "
        f"{e.n_notes if e else '?'} per-note rows",
        flush=True,
    )
    psp(
        "ingest",
        "--scores",
        str(exp / "scores.csv"),
        "--maps",
        str(exp / "maps"),
        "--notes",
        str(notes),
        "--out",
        str(lb),
        "--no-progress",
    )
    return lb


def per_pair(pred: pd.DataFrame, model: str) -> pd.DataFrame:
    """A model's prediction per test pair (mean over its seeds)."""
    g = pred[pred["model"] == model].groupby(["player_id", "map_id"], as_index=False)
    return g.agg(y_true=("y_true", "first"), y_pred=("y_pred", "mean"))


def fit_table(fit: Path) -> dict:
    """Per model MSE ± SE, r, within-map r; Wilcoxon of the agent models against the references (printed)."""
    pred = pd.read_csv(fit / "predictions.csv", dtype={"player_id": str, "map_id": str})
    out = {"models": {}, "tests": []}
    print(f"\n{'model':<26} {'mse':>8} {'± se':>8} {'r':>7} {'within r':>9} {'n':>5}")
    for name in MODELS:
        a = per_pair(pred, name)
        if not len(a):
            continue
        e = mse_se(a["y_true"], a["y_pred"])
        with warnings.catch_warnings():  # the mean model is constant: its r is undefined (nan)
            warnings.simplefilter("ignore")
            r = pearson_r(a["y_true"], a["y_pred"])
            w = within_pearson_r(a["y_true"], a["y_pred"], a["map_id"]).value
        out["models"][name] = {"mse": e.value, "se": e.se, "r": r, "within_r": w, "n": int(len(a))}
        print(f"{name:<26} {e.value:>8.5f} {e.se:>8.5f} {r:>7.3f} {w:>9.3f} {len(a):>5}")
    for name in TESTED:
        for ref in REFERENCES:
            if name not in out["models"] or ref not in out["models"]:
                continue
            both = per_pair(pred, name).merge(per_pair(pred, ref), on=["player_id", "map_id"], suffixes=("", "_r"))
            t = wilcoxon_paired(both["y_true"], both["y_pred"], both["y_pred_r"])
            out["tests"].append({"model": name, "reference": ref, "p": t.p, "n": t.n, "effect": t.effect})
            print(
                f"  {name} vs {ref}: Wilcoxon p = {t.p:.2g} (n {t.n}, rank-biserial {t.effect:+.2f}; negative: "
                f"{name} has the smaller squared errors)"
            )
    return out


def held_out_maps(out: Path, args) -> dict:
    a, b = worlds(out, args)
    donor(b, args)
    lb = leaderboard(a, out)
    gen = ("generate", "--workspace", str(lb), "--generator", str(b), "--agents-per-map", str(args.agents), "--quiet")
    psp(*gen, "--n-traj", str(args.n_traj), "--no-trajectories")
    k = pd.read_csv(lb / "synthetic" / "K.csv")
    print(
        f"K-agents rows: {len(k)} on {k['map_id'].nunique()} maps, mean score {k['score'].mean():.3f} "
        f"(sd across maps {k.groupby('map_id')['score'].mean().std():.3f})"
    )
    psp(*gen, "--synthetic", "oracle", "--top-agents", str(args.top_agents))
    fit = lb / "fit"
    if not (fit / "predictions.csv").exists():
        psp(
            "fit",
            "--workspace",
            str(lb),
            "--split",
            "maps",
            "--seeds",
            str(args.fit_seeds),
            "--synthetic",
            FIT_CONFIGS,
            "--quiet",
        )
    return {"k_rows": int(len(k)), "k_mean": float(k["score"].mean()), **fit_table(fit)}


def cpu_seconds() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def real_observed(folder: str, difficulty: str, player: str, replay: str) -> tuple[pd.DataFrame, float]:
    """A real replay's per-note outcomes (map_id, player_id, t = the note's song time, good) and its TorchSaber
    score on its map."""
    from generator.beatmap import load_beatmap
    from generator.replay.load import load_recording
    from generator.replay.types import EVENT_BOMB, EVENT_GOOD
    from generator.torchsaber.simulate import simulate

    rec = load_recording(DATA / "replays" / replay)
    ev = rec.events
    keep = ev.event_type != EVENT_BOMB
    obs = pd.DataFrame(
        {
            "map_id": folder,
            "player_id": player,
            "t": ev.spawn_time[keep],
            "good": (ev.event_type[keep] == EVENT_GOOD).astype(int),
        }
    )
    score = float(simulate(load_beatmap(DATA / "maps" / folder, difficulty), rec).score)
    return obs, score


def real_maps(out: Path, args) -> list[dict]:
    """B's panel on each real map with a replay: band scores beside the replay's score; observed AUROC."""
    from psp.playtest import playtest, playtest_summary
    from psp.workspace import Workspace

    b = out / "world-b"
    rows = []
    for folder, diff, player, replay in REAL:
        obs, real = real_observed(folder, diff, player, replay)
        path = out / f"observed-{folder}.csv"
        obs.to_csv(path, index=False)
        t0, c0 = time.perf_counter(), cpu_seconds()
        data = playtest(
            Workspace.at(out / "lb"),
            DATA / "maps" / folder,
            diff,
            args.agents,
            0,
            generator=b,
            observed=path,
            n_traj=args.n_traj,
        )
        s = playtest_summary(data)
        rows.append(
            {
                "map": f"{folder} {diff}",
                "notes": int(len(data.note_times)),
                "real_score": real,
                "real_failures": int((obs["good"] == 0).sum()),
                "bands": [x["mean_score"] for x in s["bands"]],
                "observed_auroc": s["observed_auroc"],
                "by_band": data.observed["by_band"],
                "seconds": time.perf_counter() - t0,
                "cpu_seconds": cpu_seconds() - c0,
            }
        )
        r = rows[-1]
        print(
            f"{r['map']:<28} notes {r['notes']:>5}  real {real:.3f} ({r['real_failures']} failures)  bands "
            + " ".join(f"{x:.3f}" for x in r["bands"])
            + f"  AUROC {'n/a' if r['observed_auroc'] is None else round(r['observed_auroc'], 3)}"
            + f"  {r['seconds']:.0f} s",
            flush=True,
        )
    return rows


def speed_point(out: Path, agents: int, n_traj: int | None, threads: int = 0) -> dict:
    """Seconds (wall and this process's CPU) of one panel of ``agents`` on King For A Day ExpertPlus with B's
    model (``n_traj`` candidates a chunk, None: the panel's default 32; ``threads`` torch threads, 0: torch's
    default as psp playtest runs, 1: as a psp generate worker runs), and a digest of its rows (each agent's
    score and emitted poses: equal digests, the same panel)."""
    import generator  # noqa: F401  (first, as `psp` imports it: the package's thread settings precede torch's)
    from psp.playtest import playtest
    from psp.workspace import Workspace

    if threads:  # after generator's thread settings
        import torch

        torch.set_num_threads(threads)

    t0, c0 = time.perf_counter(), cpu_seconds()
    data = playtest(
        Workspace.at(out / "lb"),
        DATA / "maps" / SPEED_MAP[0],
        SPEED_MAP[1],
        agents,
        0,
        generator=out / "world-b",
        n_traj=n_traj,
    )
    seconds, cpu = time.perf_counter() - t0, cpu_seconds() - c0
    h = hashlib.sha256()
    for p, score in sorted(zip(data.panel["player_id"].astype(str), data.panel["score"].astype(float))):
        h.update(p.encode() + repr(score).encode() + np.ascontiguousarray(data.trajectories[p][1]).tobytes())
    return {
        "agents": agents,
        "n_traj": int(data.n_traj),
        "notes": int(len(data.note_times)),
        "seconds": seconds,
        "cpu_seconds": cpu,
        "digest": h.hexdigest()[:16],
        "threads": threads or "default",
        "code": str(Path(sys.modules["psp"].__file__).parent.parent),
    }


def speed_in_process(out: Path, code: Path, agents: int, n_traj: int | None, threads: int = 0) -> dict:
    """:func:`speed_point` in a fresh process running the packages under ``code`` (a baseline copy or ROOT)."""
    cmd = [sys.executable, __file__, "--out", str(out.resolve()), "--speed-worker", str(agents)]
    cmd += ["--speed-n-traj", str(n_traj)] if n_traj else []
    cmd += ["--speed-threads", str(threads)] if threads else []
    env = dict(os.environ, PSP_BENCH_CODE=str(code), PYTHONPATH=str(code))
    res = subprocess.run(cmd, env=env, capture_output=True, text=True)
    if res.returncode:
        raise SystemExit(f"speed worker failed ({code}):\n{res.stderr[-3000:]}")
    return json.loads(res.stdout.strip().splitlines()[-1])


def speed(out: Path, args) -> list[dict]:
    """The panel's seconds (wall and CPU) on King For A Day ExpertPlus per ``--speed-agents``. With
    ``--speed-baseline OLD`` each size runs ``--speed-reps`` times in fresh processes, OLD's code and this tree's
    alternating (the machine is shared), with the CPU-time ratio and whether the rows are the same."""
    if not args.speed_baseline:
        res = [speed_point(out, n, args.speed_n_traj or None, args.speed_threads) for n in args.speed_agents]
        for r in res:
            print(
                f"speed: {r['agents']} agents × {r['n_traj']} candidates on {SPEED_MAP[0]} {SPEED_MAP[1]} "
                f"({r['notes']} notes): {r['seconds']:.1f} s wall, {r['cpu_seconds']:.1f} s CPU",
                flush=True,
            )
        return res
    paths = {"baseline": Path(args.speed_baseline).resolve(), "this tree": ROOT}
    res = []
    for n in args.speed_agents:
        for rep in range(args.speed_reps):
            pair = {}
            for label in ("baseline", "this tree") if rep % 2 == 0 else ("this tree", "baseline"):
                r = pair[label] = speed_in_process(out, paths[label], n, args.speed_n_traj, args.speed_threads)
                print(
                    f"speed: {n} agents × {r['n_traj']} rep {rep} {label:<9} {r['seconds']:6.1f} s wall "
                    f"{r['cpu_seconds']:6.1f} s CPU  digest {r['digest']}  ({r['code']})",
                    flush=True,
                )
            old, new = pair["baseline"], pair["this tree"]
            res.append({"rep": rep, "baseline": old, "this_tree": new, "same_rows": old["digest"] == new["digest"]})
            print(
                f"speed: {n} agents rep {rep}: CPU {old['cpu_seconds']:.1f} → {new['cpu_seconds']:.1f} s "
                f"({old['cpu_seconds'] / new['cpu_seconds']:.2f}x), same rows: {res[-1]['same_rows']}; "
                f"load average {os.getloadavg()[0]:.1f}",
                flush=True,
            )
    return res


def elite(out: Path, args) -> list[dict]:
    """The panel's strongest stratum on King For A Day ExpertPlus: its skill-matched rank, and best-of-N."""
    from psp.agents import AGENT, agent_panel
    from psp.coldstart import read_new_maps, roll_out
    from psp.donor import model_home
    from psp.generate import grid_split
    from psp.workspace import Workspace

    lb = Workspace.at(out / "lb")
    home = model_home(lb, out / "world-b")
    m = read_new_maps(DATA / "maps" / SPEED_MAP[0], SPEED_MAP[1])[0]
    panel = agent_panel(grid_split(home.ws), args.agents, 0)
    top = panel.tail(max(1, args.agents // 4))
    todo = top.assign(map_id=m.map_id, role=AGENT)[["player_id", "map_id", "role"]]
    res = []
    for selection, n_traj in (("skill", 32), ("best", 32), ("best", 64)):
        t0 = time.perf_counter()
        ro, _ = roll_out(lb, [m], todo, 0, None, n_traj, selection, home=home)
        scores = [float(r.score) for r in ro.values()]
        res.append(
            {
                "selection": selection,
                "n_traj": n_traj,
                "mean": float(np.mean(scores)),
                "scores": scores,
                "seconds": time.perf_counter() - t0,
            }
        )
        print(
            f"elite: strongest {len(top)} agents, {selection} of {n_traj}: mean {np.mean(scores):.3f} "
            f"({res[-1]['seconds']:.0f} s)",
            flush=True,
        )
    return res


CEILING_STREAM = 41  # fresh-draw stream of the ceiling plays (the world's own streams: 16, 20, 31, 12, ...)
# every real map of shared/data with Standard ExpertPlus and Expert (test-track-v4, a format test, left out)
CEILING_MAPS = tuple(
    (folder, diff)
    for folder in ("king-for-a-day", "bang", "i-bet-youll-forget", "journey", "naughty-little-demon", "werewolf-howls")
    for diff in ("ExpertPlus", "Expert")
)
CEILING_MAP_INDEX = 10**6  # a map index no world map has: the draws of a real map are keyed apart


def world_ceiling(out: Path, args) -> list[dict]:
    """The donor world's own motion model (not a learned model: the world's truth) playing the real maps with its
    strongest players by latent skill and its median ones: the most a panel drawn from this world can show."""
    from generator.beatmap import load_beatmap
    from generator.torchsaber.simulate import simulate_batch
    from generator.world import WorldReader, motion
    from generator.world.players import player_arrays, sample_players
    from generator.world.store import play_motion, sample_draws
    from psp.workspace import Workspace

    if args.ceiling_population:  # a population of this size drawn as the world draws its players
        players = sample_players(
            args.ceiling_population, np.random.default_rng([0, CEILING_STREAM]), skill_tail=args.ceiling_tail
        )
    else:
        players = WorldReader.open(Workspace.at(out / "world-b").world_paths()).players
    order = np.argsort(-players["skill"].to_numpy(float), kind="stable")
    groups = {
        "strongest": order[: args.ceiling_players],
        "median": order[len(order) // 2 - args.ceiling_players // 2 :][: args.ceiling_players],
    }
    rows = []
    for folder, diff in CEILING_MAPS:
        bm = load_beatmap(DATA / "maps" / folder, diff)
        for name, pis in groups.items():
            t0 = time.perf_counter()
            draws = [
                sample_draws(0, CEILING_MAP_INDEX, int(p), len(bm.notes), len(bm.walls), stream=CEILING_STREAM)
                for p in pis
            ]
            traits = player_arrays(players, pis)
            poses, times, _ = play_motion(
                motion.map_geometry(bm), traits, *(np.stack([d[i] for d in draws]) for i in range(3))
            )
            scores = [
                float(simulate_batch(bm, poses[c : c + 1], times, float(traits["height"][c]))[0].score)
                for c in range(len(pis))
            ]
            rows.append(
                {
                    "map": f"{folder} {diff}",
                    "group": name,
                    "players": len(pis),
                    "population": int(len(players)),
                    "skill_tail": args.ceiling_tail,
                    "skill": [float(x) for x in players["skill"].to_numpy(float)[pis]],
                    "mean": float(np.mean(scores)),
                    "max": float(np.max(scores)),
                    "seconds": time.perf_counter() - t0,
                }
            )
            print(
                f"world ceiling ({len(players)}, tail {args.ceiling_tail:g}): {rows[-1]['map']:<32} {name:<9} "
                f"{len(pis)} players: mean {np.mean(scores):.3f}, best {np.max(scores):.3f} "
                f"({rows[-1]['seconds']:.0f} s)",
                flush=True,
            )
    return rows


PANELS = (("model", 0), ("model", 2), ("world", 0), ("world", 2))  # (--motion, --top-agents) of --bands


def panel_bands(args) -> list[dict]:
    """A donor world's panel (``--bands WS``) on the real Expert and ExpertPlus maps, moved by the learned model
    and by the world's own motion model, with and without the population's top agents: band means per map, and
    the per-note AUROC against the real replay with failures (King For A Day ExpertPlus)."""
    from psp.playtest import playtest, playtest_summary
    from psp.workspace import Workspace

    ws = Workspace.at(args.bands)
    obs, _ = real_observed(*REAL[-1])
    observed = args.out / f"observed-{REAL[-1][0]}.csv"
    obs.to_csv(observed, index=False)
    rows = []
    for motion, top in [(m, t) for m, t in PANELS if m in args.bands_motion.split(",")]:
        for folder, diff in CEILING_MAPS:
            seen = (folder, diff) == REAL[-1][:2]
            t0, c0 = time.perf_counter(), cpu_seconds()
            d = playtest(
                ws,
                DATA / "maps" / folder,
                diff,
                args.agents,
                0,
                observed=observed if seen else None,
                motion=motion,
                top=top,
            )
            s = playtest_summary(d)
            rows.append(
                {
                    "motion": motion,
                    "top_agents": top,
                    "map": f"{folder} {diff}",
                    "difficulty": diff,
                    "bands": [b["mean_score"] for b in s["bands"]],
                    "observed_auroc": s["observed_auroc"],
                    "cpu_seconds": cpu_seconds() - c0,
                    "seconds": time.perf_counter() - t0,
                }
            )
            r = rows[-1]
            print(
                f"bands: {motion:<5} top {top}  {r['map']:<32} "
                + " ".join(f"{x:.3f}" for x in r["bands"])
                + ("" if r["observed_auroc"] is None else f"  AUROC {r['observed_auroc']:.3f}")
                + f"  {r['cpu_seconds']:.1f} CPU s",
                flush=True,
            )
        for diff in ("ExpertPlus", "Expert"):
            b = np.array(
                [
                    r["bands"]
                    for r in rows
                    if r["motion"] == motion and r["top_agents"] == top and r["difficulty"] == diff
                ]
            )
            print(
                f"bands: {motion:<5} top {top}  mean of {len(b)} {diff:<10} " + " ".join(f"{x:.3f}" for x in b.mean(0))
            )
    return rows


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--scale", default="micro", help="world scale of A and B (default micro, sized below)")
    p.add_argument("--songs", type=int, default=40)
    p.add_argument("--players", type=int, default=80)
    p.add_argument("--plays", type=int, default=10, help="median plays a player (micro)")
    p.add_argument("--preset", default="micro", help="player-model preset trained on B (default micro)")
    p.add_argument("--minutes", type=float, default=3.0, help="training minutes on B (default 3)")
    p.add_argument("--steps", type=int, default=0, help="train B for exactly this many steps instead of --minutes")
    p.add_argument("--agents", type=int, default=8, help="agents per map (default 8)")
    p.add_argument(
        "--top-agents", type=int, default=2, help="the world-motion panel's top agents (oracle-agents; default 2)"
    )
    p.add_argument("--n-traj", type=int, default=8, help="candidates per chunk of the panel's rows (default 8)")
    p.add_argument("--fit-seeds", type=int, default=2)
    p.add_argument("--real", action="store_true")
    p.add_argument("--speed", action="store_true")
    p.add_argument("--speed-agents", type=lambda s: [int(x) for x in s.split(",")], default=[8, 32])
    p.add_argument("--speed-n-traj", type=int, default=0, help="candidates a chunk for --speed (default 32)")
    p.add_argument(
        "--speed-threads",
        type=int,
        default=0,
        help="torch threads for --speed (default torch's; 1: as generate's workers)",
    )
    p.add_argument("--speed-baseline", help="a baseline copy of the code: --speed alternates it with this tree")
    p.add_argument("--speed-reps", type=int, default=3, help="runs per code path with --speed-baseline")
    p.add_argument("--speed-worker", type=int, default=0, help=argparse.SUPPRESS)
    p.add_argument("--elite", action="store_true")
    p.add_argument("--ceiling", action="store_true", help="world B's own motion model on real maps (item 6)")
    p.add_argument("--ceiling-players", type=int, default=5)
    p.add_argument(
        "--ceiling-population",
        type=int,
        default=0,
        help="draw this many players as the world does (4000 = the tiny world) instead of world B's",
    )
    p.add_argument(
        "--ceiling-tail",
        type=float,
        default=0.0,
        help="with --ceiling-population: the drawn players' skill_tail (world config; 2 = players.ELITE_SKILL_TAIL)",
    )
    p.add_argument(
        "--bands",
        type=Path,
        default=None,
        metavar="WORLD_WS",
        help="a world workspace with a trained model: its panel (--agents) on the real Expert/ExpertPlus maps, "
        "learned model against the world's motion model, with and without the top 2 agents",
    )
    p.add_argument("--bands-motion", default="model,world", help="with --bands: the motions to play (model,world)")
    p.add_argument("--skip-fit", action="store_true", help="only the --real/--speed/--elite/--ceiling/--bands parts")
    args = p.parse_args(argv)
    if args.speed_worker:  # one timed panel for --speed-baseline, in this process's code
        print(json.dumps(speed_point(args.out, args.speed_worker, args.speed_n_traj or None, args.speed_threads)))
        return 0
    args.out.mkdir(parents=True, exist_ok=True)
    path = args.out / "leaderboard-bench.json"
    res = json.loads(path.read_text()) if path.exists() else {}  # the parts of earlier runs are kept
    res.update(
        {"args": {k: str(v) for k, v in vars(args).items()}, "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())}
    )
    if not args.skip_fit:
        res["held_out_maps"] = held_out_maps(args.out, args)
    if args.real:
        res["real"] = real_maps(args.out, args)
    if args.speed:
        res["speed"] = speed(args.out, args)
    if args.elite:
        res["elite"] = elite(args.out, args)
    if args.ceiling:
        res["ceiling"] = world_ceiling(args.out, args)
    if args.bands:
        res["bands"] = panel_bands(args)
    path.write_text(json.dumps(res, indent=2, default=float))
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
