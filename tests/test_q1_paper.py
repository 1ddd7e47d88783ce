"""The paper's Q1/Q2 protocol (issue 25 item 6): psp.elite's plan on a micro world — elite from the held-out
top 5 % by R score, one exemplar set a player on every map, the most-played maps of each level, N_ref 0, 1, 5 —
and the report's answer on a hand-made frame (per-level percentiles, the Wilcoxon tests, psp's extra apart)."""

from __future__ import annotations

import argparse
import json
from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest
import torch
from scipy import stats

from generator.errors import TableError
from generator.io import write_csv_atomic
from generator.model.cache import build_cache, play_roles
from generator.model.config import preset
from generator.model.plays import WorldPlays
from generator.rollout.grid import JobMaker
from generator.world import WorldReader
from generator.world.builder import WORLD_VERSION
from psp.cli import generate as cli_generate
from psp.elite import (
    ELITE_SHARE,
    MIN_MAPS_PER_LEVEL,
    N_REFS,
    FixedExemplarMaker,
    maps_per_level,
    q1_protocol,
)
from psp.generate import GenerateRequest, plan_jobs
from psp.splits import Split, paper_split, read_split
from psp.tables import load_scores
from psp.workspace import Workspace
from reports import build
from reports import questions as Q
from reports.sample import write_sample_workspace


@pytest.fixture(scope="module")
def world(mini_world):
    ws = Workspace.at(mini_world)
    human = load_scores(ws.human_csv).human
    split = paper_split(human, seed=0)
    maps = pd.read_csv(ws.maps_csv, dtype={"map_id": str, "difficulty": str})
    return ws, human.frame, maps, split


@pytest.fixture(scope="module")
def protocol(world):
    _, human, maps, split = world
    return q1_protocol(human, maps, split, seed=3)


def test_maps_per_level_scales_the_papers_hundred():
    assert maps_per_level(17_000) == 100 and maps_per_level(170_000) == 100  # the paper's world, and at most 100
    assert maps_per_level(840) == 5  # tiny: ≈ 840 maps a level
    assert maps_per_level(18) == MIN_MAPS_PER_LEVEL and maps_per_level(2) == 2  # never more than a level has


def test_elite_are_the_held_out_top_share_by_r_score(world, protocol):
    _, _, _, split = world
    held = {str(p) for p in split.holdout_players}
    r = split.train[split.train["player_id"].astype(str).isin(held)]
    mean = r.groupby("player_id")["score"].mean().sort_values(ascending=False)
    k = max(1, round(ELITE_SHARE * len(mean)))
    assert protocol.elite["player_id"].tolist() == list(mean.index[:k])
    assert set(protocol.players["player_id"]) <= set(protocol.elite["player_id"]) <= held
    test_only = set(split.test["player_id"]) - set(r["player_id"])  # N's answers never rank a player
    assert not test_only & set(protocol.elite["player_id"])


def test_maps_are_the_most_played_of_each_level(world, protocol):
    _, human, maps, _ = world
    players = human.groupby("map_id")["player_id"].nunique()
    levels = maps.set_index("map_id")["difficulty"]
    for lv, g in protocol.maps.groupby("difficulty"):
        pool = players[players.index.map(levels) == lv].reset_index()
        pool = pool.sort_values(["player_id", "map_id"], ascending=[False, True])
        n = maps_per_level(int((levels == lv).sum()))
        assert g["map_id"].tolist() == pool["map_id"].head(n).tolist(), lv
    assert protocol.maps["difficulty"].nunique() == maps["difficulty"].nunique()
    order = list(dict.fromkeys(protocol.maps["difficulty"]))
    assert order == Q.order_difficulty(order)  # levels in the game's order


def test_jobs_every_player_on_every_map_at_nref_0_1_5(protocol):
    jobs = protocol.jobs(32)
    assert set(jobs["exemplars"]) == {"elite"}
    assert set(zip(jobs["n_ref"], jobs["n_traj"], jobs["selection"])) == {
        *((n, 32, "best") for n in N_REFS),
        *((n, 1, "argmax") for n in N_REFS),
    }
    per_variant = jobs.groupby(["n_ref", "selection"]).size()
    assert (per_variant == len(protocol.players) * len(protocol.maps)).all()
    assert set(jobs["map_id"]) == set(protocol.maps["map_id"])
    assert set(jobs["player_id"]) == set(protocol.players["player_id"])


def test_exemplars_are_the_players_own_plays_off_the_protocol(world, protocol):
    _, human, _, split = world
    banned = set(split.holdout_maps) | set(split.dropped_maps) | set(protocol.maps["map_id"])
    for p, ex in protocol.exemplars.items():
        played = set(human.loc[human["player_id"] == p, "map_id"])
        assert ex and set(ex) <= played - banned and len(ex) <= max(N_REFS) and len(set(ex)) == len(ex)
    again = q1_protocol(human, world[2], split, seed=3)
    assert again.exemplars == protocol.exemplars and again.record(32) == protocol.record(32)  # deterministic


def test_generate_plans_the_protocol_beside_the_grid(world, protocol):
    ws, _, _, split = world
    req = GenerateRequest(grid=("N",), selection=("best",), n_traj=(4,), elite_paper=True, seed=3)
    jobs = plan_jobs(ws, req, split)
    elite = jobs[jobs["exemplars"] == "elite"].drop(columns="job_seed").reset_index(drop=True)
    want = protocol.jobs(4).drop(columns="job_seed")
    pd.testing.assert_frame_equal(
        elite.sort_values(list(want.columns)).reset_index(drop=True),
        want.sort_values(list(want.columns)).reset_index(drop=True),
    )
    assert len(jobs[jobs["exemplars"] == "own"]) == len(split.test)  # the grid as before
    plain = plan_jobs(ws, GenerateRequest(grid=("N",), selection=("best",), n_traj=(4,), seed=3), split)
    assert not (plain["exemplars"] == "elite").any()


@pytest.fixture(scope="module")
def maker(world, protocol):
    ws, _, _, split = world
    reader = WorldReader.open(ws.world_paths())
    source = WorldPlays(reader, WORLD_VERSION)
    roles = play_roles(source.plays(), split.main, split.holdout_players, split.holdout_maps, split.dropped_maps)
    cache = build_cache(source, roles, source.identity(), progress=False)
    cfg, _ = preset("micro")
    heights = dict(zip(reader.players["player_id"].astype(str), reader.players["height"].astype(float)))
    base = JobMaker(cache, SimpleNamespace(cfg=cfg), reader.beatmap, heights)
    return FixedExemplarMaker.of(base, protocol)


def _row(jobs, **want):
    m = np.ones(len(jobs), bool)
    for k, v in want.items():
        m &= (jobs[k] == v).to_numpy()
    return next(jobs[m].itertuples())


def test_a_player_shows_the_same_exemplars_on_every_map(protocol, maker):
    jobs = protocol.jobs(4)
    p = protocol.players["player_id"].iloc[0]
    maps = protocol.maps["map_id"].tolist()
    made = {m: maker.job(_row(jobs, player_id=p, map_id=m, n_ref=5, selection="best")) for m in maps[:4]}
    first_job, n = made[maps[0]]
    assert n == min(5, len(protocol.exemplars[p])) and n > 0
    for job, k in made.values():
        assert k == n
        assert torch.equal(job.exemplars.history, first_job.exemplars.history)
        assert torch.equal(job.exemplars.chunk, first_job.exemplars.chunk)
    one, k1 = maker.job(_row(jobs, player_id=p, map_id=maps[1], n_ref=1, selection="argmax"))
    assert k1 == 1 and any(torch.equal(one.exemplars.history[0], h) for h in first_job.exemplars.history)
    zero, k0 = maker.job(_row(jobs, player_id=p, map_id=maps[2], n_ref=0, selection="best"))
    assert k0 == 0
    own = jobs.assign(exemplars="own").iloc[:2]  # an own row is the base maker's: exemplars drawn per job
    assert maker.job(next(own.itertuples()))[1] >= 0


# --------------------------------------------------------------------------- the report's answer


def _hand_inputs(root, record: bool = True):
    """Two held-out elite players h1, h2 on four maps (Easy e1, e2; Hard x1, x2) at N_ref 0 and 5 plus argmax,
    recorded in ``root``'s K.json as psp generate --elite paper does; a training player t1's psp-extra elite
    row on n1; ten humans a map with scores 0.05, 0.15, …, 0.95."""
    maps = pd.DataFrame({"map_id": ["e1", "e2", "x1", "x2", "n1"], "difficulty": ["Easy"] * 2 + ["Hard"] * 3})
    rows = [(f"u{i}", m, 0.05 + 0.1 * i) for m in maps["map_id"] for i in range(10)]
    human = pd.DataFrame(rows, columns=["player_id", "map_id", "score"])
    scores = {  # (player, map) -> N_ref 0, N_ref 5, argmax at 5
        ("h1", "e1"): (0.30, 0.72, 0.60),
        ("h2", "e1"): (0.40, 0.92, 0.50),
        ("h1", "e2"): (0.20, 0.82, 0.70),
        ("h2", "e2"): (0.52, 0.62, 0.40),
        ("h1", "x1"): (0.10, 0.48, 0.30),
        ("h2", "x1"): (0.22, 0.88, 0.20),
        ("h1", "x2"): (0.32, 0.58, 0.10),
        ("h2", "x2"): (0.12, 0.98, 0.90),
    }
    rows = []
    for (p, m), (s0, s5, a5) in scores.items():
        rows += [(p, m, s0, 0, 32, "best"), (p, m, s5, 5, 32, "best"), (p, m, a5, 5, 1, "argmax")]
    rows.append(("t1", "n1", 0.99, 5, 32, "best"))  # psp's extra: an elite training player
    k = pd.DataFrame(rows, columns=["player_id", "map_id", "score", "n_ref", "n_traj", "selection"])
    k = k.assign(exemplars="elite", source="K", seed=0)
    split = Split(
        "paper",
        train=pd.DataFrame({"player_id": ["h1", "h2"], "map_id": ["r1", "r1"], "score": [0.8, 0.9]}),
        test=pd.DataFrame({"player_id": ["h1"], "map_id": ["n1"], "score": [0.5]}),
        seed=0,
        main=human.iloc[:0],
        holdout_players=("h1", "h2"),
        holdout_maps=("n1", "r1"),
    )
    if record:
        meta = Workspace.at(root).synthetic_meta("K")
        meta.parent.mkdir(parents=True, exist_ok=True)
        rec = {"players": ["h1", "h2"], "elite": ["h1", "h2"], "exemplars": {"h1": ["a", "b"], "h2": ["c"]}}
        meta.write_text(json.dumps({"model": "x", "q1_paper": rec}))
    return SimpleNamespace(synthetic={"K": k}, human=human, maps=maps, split=split, workspace=root), scores


def _scipy_p(d) -> float:
    """scipy's two-sided Wilcoxon p as reports.stats computes it: exact without ties, else the tie-corrected
    normal approximation (no continuity correction); zero differences dropped."""
    d = np.asarray(d, float)
    d = d[d != 0]
    ties = np.unique(np.abs(d)).size < d.size
    return stats.wilcoxon(d, method="approx" if ties else "exact", correction=False).pvalue


def test_q1_paper_percentiles_by_level_by_hand(tmp_path):
    inp, scores = _hand_inputs(tmp_path)
    a = Q.q1_elite(inp)
    by = a.tables["paper_by_level"].set_index(["n_ref", "difficulty"])
    pct = {key: 100 * (np.floor((s5 - 0.05) / 0.1) + 1) / 10 for key, (_, s5, _) in scores.items()}  # none tie
    easy = [v for (p, m), v in pct.items() if m.startswith("e")]
    hard = [v for (p, m), v in pct.items() if m.startswith("x")]
    assert by.loc[(5, "Easy"), "median_percentile"] == pytest.approx(np.median(easy))
    assert by.loc[(5, "Hard"), "median_percentile"] == pytest.approx(np.median(hard))
    assert by.loc[(5, "all"), "median_percentile"] == pytest.approx(np.median(easy + hard))
    assert by.loc[(5, "all"), "rollouts"] == 8 and by.loc[(5, "all"), "players"] == 2  # t1's row is not in it
    assert by.loc[(5, "all"), "p"] == pytest.approx(_scipy_p(np.array(easy + hard) - 50.0), rel=1e-9)
    test = a.tables["paper_nref5_vs_nref0"].set_index("difficulty")
    p0 = {key: 100 * (np.floor((s0 - 0.05) / 0.1) + 1) / 10 for key, (s0, _, _) in scores.items()}
    d = np.array([pct[key] - p0[key] for key in scores])
    assert test.loc["all", "diff"] == pytest.approx(d.mean()) and test.loc["all", "pairs"] == 8
    assert test.loc["all", "p"] == pytest.approx(_scipy_p(d), rel=1e-9)
    assert a.numbers["paper"]["median_percentile"]["N_ref 5"] == pytest.approx(np.median(easy + hard))
    assert a.headline.startswith("Q1 (paper protocol") and "psp extra" in a.headline
    assert any("exemplars per player 1–2" in n for n in a.notes)
    per_map = a.tables["per_map"]  # psp's extra keeps its keys, with the training player's row alone
    assert per_map["map_id"].tolist() == ["n1"] and a.numbers["n_maps"] == 1


def test_q2_paper_best_against_argmax_by_hand(tmp_path):
    inp, scores = _hand_inputs(tmp_path)
    a = Q.q2_selection(inp)
    tbl = a.tables["paper_variants"].set_index("n_ref")
    d = np.array([s5 - a5 for _, s5, a5 in scores.values()])
    assert tbl.loc[5, "pairs"] == 8 and tbl.loc[5, "diff_vs_argmax"] == pytest.approx(d.mean())
    assert tbl.loc[5, "p"] == pytest.approx(_scipy_p(d), rel=1e-9)
    assert a.headline.startswith("Q2 (paper protocol") and a.numbers["paper"]["n_ref"] == 5


def test_missing_paper_rows_say_what_to_run(tmp_path):
    inp, _ = _hand_inputs(tmp_path, record=False)  # no protocol in K.json: every elite row is psp's extra
    a = Q.q1_elite(inp)
    assert a.numbers["n_maps"] == 5 and not any(n.startswith("Paper protocol:") for n in a.notes)
    inp, _ = _hand_inputs(tmp_path / "b")
    k = inp.synthetic["K"]
    inp.synthetic["K"] = k[k["player_id"] == "t1"]
    a = Q.q1_elite(inp)
    assert "paper_by_level" not in a.tables and a.headline.startswith("Q1: ")  # the extra as before
    assert any(n == f"Paper protocol not run: {Q.Q1_PAPER_COMMAND}" for n in a.notes)
    assert any("not run" in n and "--elite paper" in n for n in Q.q2_selection(inp).notes)


def _parse(*argv):
    p = argparse.ArgumentParser()
    cli_generate.register(p.add_subparsers())
    return cli_generate.request(p.parse_args(["generate", "--workspace", "WS", *argv]))


def test_cli_elite_values():
    assert not _parse().elite and not _parse().elite_paper
    bare = _parse("--elite")
    assert bare.elite and not bare.elite_paper  # psp's extra, as before
    paper = _parse("--elite", "paper", "--grid", "N")
    assert paper.elite_paper and not paper.elite and paper.grid == ("N",)
    both = _parse("--elite", "n,paper")
    assert both.elite and both.elite_paper
    with pytest.raises(TableError, match="--elite"):
        _parse("--elite", "top")


def test_report_shows_the_paper_protocol_beside_the_extra(tmp_path):
    root = write_sample_workspace(tmp_path / "ws", seed=5, n_players=16, n_maps=12, embeds=(2,), seeds=(0,))
    ws = Workspace.at(root)
    split = read_split(ws.splits_dir / "paper")
    k = pd.read_csv(ws.synthetic_csv("K"), dtype={"player_id": str, "map_id": str})
    players = sorted(map(str, split.holdout_players))[:2]
    maps = sorted(pd.read_csv(ws.human_csv, dtype={"map_id": str})["map_id"].unique())[:4]
    rng = np.random.default_rng(0)
    rows = [
        (p, m, float(rng.uniform(0.3, 0.9)), "K", n, t, sel, "elite", 0)
        for p in players
        for m in maps
        for n in N_REFS
        for t, sel in ((32, "best"), (1, "argmax"))
    ]
    paper = pd.DataFrame(rows, columns=k.columns[:9])
    write_csv_atomic(ws.synthetic_csv("K"), pd.concat([k, paper], ignore_index=True))
    rec = {"players": players, "elite": players, "exemplars": {p: ["x"] * 5 for p in players}, "maps_rule": "test"}
    ws.synthetic_meta("K").write_text(json.dumps({"q1_paper": rec}))
    paths = build.write_report(root, n_boot=20, formats="html")
    doc = json.loads(paths["questions"].read_text())
    assert doc["q1"]["headline"].startswith("Q1 (paper protocol") and doc["q1"]["per_map"]  # the extra kept
    assert {r["n_ref"] for r in doc["q1"]["paper_by_level"]} == set(N_REFS)
    assert doc["q2"]["paper"]["n_ref"] == 5 and doc["q2"]["variants"]  # the own-exemplar Q2 kept beside it
    html = paths["html"].read_text()
    assert "Paper protocol, per N_ref and level" in html and "psp extra, an elite training player" in html
