"""The world's opt-in skill tail: off by default and bit-identical to the draws before it existed;
on, it raises the strongest players' skill and leaves the lower strata's traits exactly as drawn."""

from __future__ import annotations

import hashlib
import json

import numpy as np
import pandas as pd
import pytest

from generator.errors import WorldError
from generator.world.config import preset
from generator.world.players import ELITE_SKILL_TAIL, TAIL_START, sample_players, stretch_tail
from psp.cli import main

# sha256 of sample_players(500, default_rng([7, 2])) at commit d992ebe, before the skill tail existed
OLD_DRAW_SHA256 = "bf028631d16c45f217d7eb3da368bcf910a98e68fd7ff0a1cb04626dd7440724"


def _digest(df: pd.DataFrame) -> str:
    """A hash of every column's values (ids as text, traits as float64 bytes)."""
    h = hashlib.sha256()
    for c in df.columns:
        h.update(c.encode())
        h.update(df[c].to_numpy().astype(str if c == "player_id" else np.float64).tobytes())
    return h.hexdigest()


def test_default_draws_are_the_old_ones():
    assert _digest(sample_players(500, np.random.default_rng([7, 2]))) == OLD_DRAW_SHA256
    assert _digest(sample_players(500, np.random.default_rng([7, 2]), skill_tail=0.0)) == OLD_DRAW_SHA256


def test_stretch_tail_moves_only_the_tail():
    g = np.array([-3.0, 0.0, TAIL_START, TAIL_START + 0.5, TAIL_START + 1.0])
    assert stretch_tail(g, 0.0) is g
    out = stretch_tail(g, 2.0)
    np.testing.assert_array_equal(out[:3], g[:3])
    np.testing.assert_allclose(out[3:], g[3:] + 2.0 * (g[3:] - TAIL_START))


def test_tail_raises_the_top_and_keeps_the_lower_strata():
    n = 4000
    base = sample_players(n, np.random.default_rng([0, 41]))
    tail = sample_players(n, np.random.default_rng([0, 41]), skill_tail=ELITE_SKILL_TAIL)
    s0, s1 = base["skill"].to_numpy(), tail["skill"].to_numpy()
    for q, gain in ((0.99, 0.2), (0.999, 0.6)):  # measured: +0.29 and +0.83 (skill sd ≈ 0.6)
        assert np.quantile(s1, q) > np.quantile(s0, q) + gain
    assert np.median(s1) == pytest.approx(np.median(s0), abs=1e-3)
    changed = ~(base.drop(columns="player_id") == tail.drop(columns="player_id")).all(axis=1).to_numpy()
    assert 0.015 < changed.mean() < 0.03  # P(g > 2) = 2.3 % of a normal population
    assert (s1[changed] >= s0[changed]).all()
    median5 = np.argsort(-s0, kind="stable")[n // 2 - 2 :][:5]  # benchmarks/leaderboard.py's median band
    pd.testing.assert_frame_equal(base.iloc[median5], tail.iloc[median5])


def test_config_field_is_off_and_unrecorded_by_default():
    assert "skill_tail" not in preset("micro").to_dict()  # world manifests as before the field existed
    assert preset("micro", skill_tail=2.0).to_dict()["skill_tail"] == 2.0
    with pytest.raises(WorldError):
        preset("micro", skill_tail=-1.0)


def test_psp_world_skill_tail_builds_another_world(tmp_path):
    """``psp world --skill-tail`` reaches the builder: the manifest records it and the strongest players differ."""
    worlds = {}
    for tail in (0.0, ELITE_SKILL_TAIL):
        out = tmp_path / f"w{tail:g}"
        argv = ["world", "--scale", "micro", "--seed", "1", "--out", str(out), "--skill-tail", str(tail), "--quiet"]
        assert main(argv) == 0  # seed 1: 4 of micro's 60 players are above TAIL_START (seed 0 has none)
        manifest = json.loads((out / "manifest.json").read_text())
        assert manifest["config"].get("skill_tail", 0.0) == tail
        worlds[tail] = pd.read_csv(out / "world" / "players.csv")
    s0, s1 = worlds[0.0]["skill"].to_numpy(), worlds[ELITE_SKILL_TAIL]["skill"].to_numpy()
    assert s1.max() > s0.max() and np.median(s1) == pytest.approx(np.median(s0))
