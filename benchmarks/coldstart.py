"""Cold-start recommendations and the playtest report, timed; and whether the band ranking helps.

.venv/bin/python benchmarks/coldstart.py time WS MAPS_DIR PLAYER
    psp recommend --maps on MAPS_DIR: cold (WS/synthetic/new-maps/ removed first: run it on a scratch copy of
    a workspace) and warm (the cache filled); wall seconds of each, as a user runs them.
.venv/bin/python benchmarks/coldstart.py playtest WS MAP_DIR DIFFICULTY [AGENTS]
    psp playtest wall seconds (HTML + PDF).
.venv/bin/python benchmarks/coldstart.py band WS MAPS_DIR [N_PLAYERS]
    For every N player (or the first N_PLAYERS by id): rank the maps of MAPS_DIR by P(score in the
    player's default band), as psp recommend --maps does (the panel's and the player's rollouts, fold-in
    of the maps), and check against a fresh play of the player on each map by the world's own motion
    model (the player's true traits; the oracle's rule, on maps the world never had): is the top map's
    true score in the band more often than the easiest map's (the highest predicted score)?
"""

from __future__ import annotations

import copy
import shutil
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # the package, not benchmarks/generator.py

import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

PSP = [sys.executable, "-m", "psp"]


def timed(cmd: list[str]) -> tuple[float, str]:
    t0 = time.perf_counter()
    out = subprocess.run(cmd, capture_output=True, text=True)
    if out.returncode:
        raise SystemExit(f"{' '.join(cmd)} failed:\n{out.stderr}")
    return time.perf_counter() - t0, out.stdout


def time_recommend(ws: Path, maps: Path, player: str) -> None:
    shutil.rmtree(ws / "synthetic" / "new-maps", ignore_errors=True)
    cmd = PSP + ["recommend", "--workspace", str(ws), "--player", player, "--maps", str(maps), "--quiet"]
    cold, text = timed(cmd)
    warm, _ = timed(cmd)
    print(text)
    print(f"psp recommend --maps ({maps}): cold {cold:.1f} s, warm {warm:.1f} s")


def time_playtest(ws: Path, map_dir: Path, difficulty: str, agents: int) -> None:
    out = Path("/tmp") / f"playtest-bench-{int(time.time())}"
    secs, text = timed(
        PSP
        + [
            "playtest",
            "--workspace",
            str(ws),
            "--map",
            str(map_dir),
            "--difficulty",
            difficulty,
            "--agents",
            str(agents),
            "--out",
            str(out),
            "--quiet",
        ]
    )
    print(text.strip())
    print(f"psp playtest {map_dir.name} {difficulty}, {agents} agents: {secs:.1f} s (report under {out})")


def true_scores(ws, maps, players: list[str], seed: int = 0) -> pd.DataFrame:
    """Fresh plays of ``players`` on brand-new ``maps`` by the world's motion model (the oracle's rule)."""
    from generator.world import WorldReader, motion
    from generator.world.oracle import ORACLE_STREAM
    from generator.world.players import player_arrays
    from generator.world.scoring import score_plays
    from generator.world.store import play_motion, sample_draws

    reader = WorldReader.open(ws.world_paths())
    index = pd.Series(np.arange(len(reader.players)), index=reader.players["player_id"].astype(str))
    pidx = index[players].to_numpy()
    out = []
    for k, m in enumerate(maps):
        bm, geom = m.beatmap, motion.map_geometry(m.beatmap)
        for s in range(0, len(pidx), 64):
            part = pidx[s : s + 64]
            draws = [
                sample_draws(seed, 10**6 + k, int(p), len(bm.notes), len(bm.walls), stream=ORACLE_STREAM) for p in part
            ]
            traits = player_arrays(reader.players, part)
            poses, times, _ = play_motion(geom, traits, *(np.stack([d[i] for d in draws]) for i in range(3)))
            res = score_plays(
                bm, poses, times, traits["height"], reader.players["player_id"].to_numpy()[part], m.map_id
            )
            out += [(players[s + i], m.map_id, float(r.score)) for i, r in enumerate(res)]
    return pd.DataFrame(out, columns=["player_id", "map_id", "truth"])


CHUNK = 24  # players rolled out per call: one rollout_many batch of 666 jobs held 16 GB and growing


def band_check(ws_dir: Path, maps_dir: Path, limit: int | None = None) -> None:
    from psp.agents import AGENT
    from psp.coldstart import default_band, panel_of, read_new_maps, roll_new_maps
    from psp.recommend import Ensemble, fold_in, recommend
    from psp.splits import read_split
    from psp.workspace import Workspace

    ws = Workspace.at(ws_dir)
    base = Ensemble.load(ws.fit_dir / "recommender")
    players = sorted(set(read_split(ws.splits_dir / "paper").test["player_id"].astype(str)) & set(base.players))
    players = players[:limit] if limit else players
    maps = read_new_maps(maps_dir)
    panel = [p for p in panel_of(ws) if p in set(base.players)]
    t0 = time.perf_counter()
    for s in range(0, len(players), CHUNK):  # cached per chunk: a killed run resumes
        roll_new_maps(ws, maps, {**{p: AGENT for p in panel}, **{p: "own" for p in players[s : s + CHUNK]}})
    rows, _ = roll_new_maps(ws, maps, {**{p: AGENT for p in panel}, **{p: "own" for p in players}})
    print(
        f"rollouts: {len(panel)} agents + {len(players)} players on {len(maps)} maps in "
        f"{time.perf_counter() - t0:.0f} s"
    )
    truth = true_scores(ws, maps, players).set_index(["player_id", "map_id"])["truth"]
    hits = {"top": 0, "easiest": 0, "same": 0}
    for p in players:
        ens = copy.deepcopy(base)
        mine = rows[rows["player_id"].isin(panel + [p])].assign(source="K")
        fold_in(ens, mine[["player_id", "map_id", "score", "source"]])
        lo, hi = default_band(ws, p)
        t = recommend(ens, p, top=None, band=(lo, hi), maps=[m.map_id for m in maps], include_played=True)
        top = t.sort_values(["p_band", "map_id"], ascending=[False, True]).iloc[0]["map_id"]
        easiest = t.sort_values(["y_pred", "map_id"], ascending=[False, True]).iloc[0]["map_id"]
        hits["same"] += top == easiest
        for key, mid in (("top", top), ("easiest", easiest)):
            hits[key] += bool(lo <= truth[(p, mid)] <= hi)
    n = len(players)
    print(f"{n} N players, {len(maps)} new maps ({', '.join(m.map_id for m in maps)}), default bands")
    print(
        f"true score in the band: top map (by P(in band)) {hits['top']}/{n} = {hits['top'] / n:.2f}; "
        f"easiest map (highest predicted) {hits['easiest']}/{n} = {hits['easiest'] / n:.2f}; "
        f"top = easiest for {hits['same']} players"
    )


def main(argv: list[str]) -> int:
    if not argv:
        print(__doc__)
        return 2
    what, rest = argv[0], argv[1:]
    if what == "time":
        time_recommend(Path(rest[0]), Path(rest[1]), rest[2])
    elif what == "playtest":
        time_playtest(Path(rest[0]), Path(rest[1]), rest[2], int(rest[3]) if len(rest) > 3 else 32)
    elif what == "band":
        band_check(Path(rest[0]), Path(rest[1]), int(rest[2]) if len(rest) > 2 else None)
    else:
        print(__doc__)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
