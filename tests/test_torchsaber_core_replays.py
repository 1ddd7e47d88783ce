"""TorchSaber against the real game: note placement, per-note verdicts, swings, score, perturbations.

Uses ``shared/data`` (skips when absent). Thresholds: the issue's targets (king-for-a-day failure
recall ≥ 0.9 and precision ≥ 0.8, measured 1.00 / 0.81 with the game's NoteCutter box), tighter where
the measured figure is far above them (benchmarks/RESULTS.md).
"""

from __future__ import annotations

import numpy as np
import pytest

from generator.beatmap import load_beatmap
from generator.replay import read_bsor
from generator.torchsaber import OUTCOME_GOOD, simulate
from generator.torchsaber.calibration import cut_centre_residuals, placement_residuals, summarize
from generator.torchsaber.events import agreement, recorded_outcomes

REPLAYS = {
    "as-it-was": ("as-it-was-normal", "Normal"),
    "bang": ("bang-normal", "Normal"),
    "naughty-little-demon": ("naughty-little-demon-easy", "Easy"),
    "king-for-a-day": ("king-for-a-day-expertplus", "ExpertPlus"),
}
_CACHE: dict = {}


def load(real_data, name):
    if name not in _CACHE:
        rp, diff = REPLAYS[name]
        bm = load_beatmap(real_data / "maps" / name, diff)
        rec = read_bsor(real_data / "replays" / f"{rp}.bsor")
        _CACHE[name] = (bm, rec)
    return _CACHE[name]


def sim(real_data, name, recording=None):
    bm, rec = load(real_data, name)
    return simulate(bm, recording if recording is not None else rec, device="cpu")


@pytest.mark.parametrize("name,rp", [("bang", "bang-normal"), ("naughty-little-demon", "naughty-little-demon-easy")])
def test_placement_matches_recorded_note_motion(real_data, name, rp):
    bm, rec = load(real_data, name)
    r = placement_residuals(bm, rec, real_data / "note-motion" / rp)
    assert r["notes"] == len(bm.notes)  # every recorded note paired with a map note
    pos = summarize(r["position"])
    # measured: mean 0.0002 / 0.00003, p95 0.0006 / 0.0001, max 0.010 / 0.002 m
    assert pos["mean"] < 0.002 and pos["p95"] < 0.005 and pos["max"] < 0.02
    late = placement_residuals(bm, rec, real_data / "note-motion" / rp, last_seconds=0.25)
    rot = summarize(late["rotation"])
    # measured over the last 0.25 s: mean 1.2°, p95 3.9°, max 6.5° (the spin-in before is not modelled)
    assert rot["mean"] < 2.0 and rot["p95"] < 6.0 and rot["max"] < 10.0


@pytest.mark.parametrize("name", list(REPLAYS))
def test_note_centres_match_the_games_at_every_cut(real_data, name):
    """Placement on all four replays (heights 1.84-2.02 m, NJS 10-23, recorded jump distances)."""
    bm, rec = load(real_data, name)
    e = cut_centre_residuals(bm, rec)
    assert e.size >= 0.98 * len(bm.notes)
    # measured: mean ≤ 0.0003 m, p95 ≤ 0.0017 m, max ≤ 0.018 m (king-for-a-day)
    assert e.mean() < 0.002 and np.percentile(e, 95) < 0.005 and e.max() < 0.03


@pytest.mark.parametrize("name", list(REPLAYS))
def test_good_cut_agreement_and_game_score(real_data, name):
    bm, rec = load(real_data, name)
    res = sim(real_data, name)
    rec_out, _ = recorded_outcomes(bm, rec.events)
    assert (rec_out >= 0).all()  # every map note has its recorded event
    a = agreement(res.outcome, rec_out)
    assert a["good_agreement"] >= 0.99
    # measured within 0.1 % (clean plays) and 0.5 % (king-for-a-day) of the recorded score
    assert abs(res.game_score_estimate - rec.recorded_score) <= 0.015 * rec.recorded_score
    assert res.bomb_hits == int((rec.events.event_type == 3).sum())


def test_king_failures_and_swings(real_data):
    bm, rec = load(real_data, "king-for-a-day")
    res = sim(real_data, "king-for-a-day")
    rec_out, m = recorded_outcomes(bm, rec.events)
    a = agreement(res.outcome, rec_out)
    assert a["failures_recorded"] == 13
    # measured 1.00 / 0.81 (13 of 13 found, 3 false alarms); the issue asks for 0.9 / 0.8
    assert a["recall"] >= 0.9 and a["precision"] >= 0.8
    assert a["good_agreement"] >= 0.995  # measured 0.9977
    both = (rec_out == OUTCOME_GOOD) & (res.outcome == OUTCOME_GOOD)
    ev = rec.events
    ours = 70 * res.pre[both] + 30 * res.post[both]
    game = 70 * np.clip(ev.pre[m[both]], 0, 1) + 30 * np.clip(ev.post[m[both]], 0, 1)
    assert np.abs(ours - game).mean() <= 1.0  # measured 0.03 points
    assert np.corrcoef(ours, game)[0, 1] >= 0.9  # measured 0.97 (issue: ≥ 0.7)


def test_king_precision_needs_the_games_cut_box(real_data):
    """The old swept-keypoint volume (each blade point's straight path) misses 2 good cuts the game's
    NoteCutter rectangle (blade now + perpendicular to the previous blade's midpoint) finds, and finds a
    bad cut the game registered later: precision 0.75 < 0.8 — the rule, not luck, lifts it."""
    from generator.torchsaber.cuts import CutConfig
    from generator.torchsaber.simulate import SimConfig

    bm, rec = load(real_data, "king-for-a-day")
    rec_out, _ = recorded_outcomes(bm, rec.events)
    quad = simulate(bm, rec, device="cpu", config=SimConfig(cut=CutConfig(swept="quad")))
    game = sim(real_data, "king-for-a-day")
    a_q, a_g = agreement(quad.outcome, rec_out), agreement(game.outcome, rec_out)
    assert a_q["precision"] < 0.8 <= a_g["precision"]
    assert a_g["recall"] >= a_q["recall"]


# ----------------------------------------------------------------------------- perturbations


def _with_poses(rec, poses):
    from dataclasses import replace

    return replace(rec, poses=poses)


def _delay_hands(rec, seconds):
    p = rec.poses.copy()
    t = rec.times
    for d in (1, 2):
        for k in range(7):
            p[:, d, k] = np.interp(t - seconds, t, rec.poses[:, d, k])
    q = p[:, 1:, 3:]
    p[:, 1:, 3:] = q / np.linalg.norm(q, axis=-1, keepdims=True)
    return _with_poses(rec, p)


@pytest.mark.parametrize("name", ["as-it-was", "naughty-little-demon"])
def test_perturbations_turn_good_cuts_into_failures(real_data, name):
    bm, rec = load(real_data, name)
    n = len(bm.notes)
    clean = sim(real_data, name)
    assert clean.n_good == n
    late = sim(real_data, name, _delay_hands(rec, 0.150))
    assert late.n_good <= 0.5 * n and late.n_miss + late.n_bad >= 0.5 * n
    swapped = rec.poses.copy()
    swapped[:, [1, 2]] = swapped[:, [2, 1]]
    sw = sim(real_data, name, _with_poses(rec, swapped))
    assert sw.n_good <= 0.2 * n and sw.n_bad >= 0.5 * n
    still = rec.poses.copy()
    still[:, 2] = still[0, 2]  # right saber never moves
    st = sim(real_data, name, _with_poses(rec, still))
    blue = bm.notes.color == 1
    assert (st.outcome[blue] != OUTCOME_GOOD).all()
    assert (st.outcome[~blue] == OUTCOME_GOOD).mean() >= 0.95


def test_cut_short_swings_rate_lower(real_data):
    bm, rec = load(real_data, "as-it-was")
    clean = sim(real_data, "as-it-was")
    p = rec.poses.copy()
    t = rec.times
    # freeze each saber 1 frame after each of its cuts for 0.25 s: no follow-through
    for i in np.flatnonzero(clean.outcome == OUTCOME_GOOD):
        d = 1 + int(bm.notes.color[i])
        k = int(np.searchsorted(t, clean.cut_time[i])) + 1
        hold = (t > t[k]) & (t < t[k] + 0.25)
        p[hold, d] = p[k, d]
    short = sim(real_data, "as-it-was", _with_poses(rec, p))
    both = (short.outcome == OUTCOME_GOOD) & (clean.outcome == OUTCOME_GOOD)
    assert both.mean() > 0.8
    assert short.post[both].mean() < clean.post[both].mean() - 0.3
    assert short.score < clean.score - 0.05


def test_bang_walls_hit_only_when_the_head_goes_into_them(real_data):
    """bang Normal has 348 crouch walls (layer 2, height 3) over lanes 0 and 3; the player hit none."""
    bm, rec = load(real_data, "bang")
    res = sim(real_data, "bang")
    assert len(bm.walls) == 348 and res.wall_hits == len(rec.metadata["walls"]["id"]) == 0
    p = rec.poses.copy()
    p[:, 0, 0] = -0.9  # head over lane 0, standing tall: into every wall there
    p[:, 0, 1] = 1.9
    into = sim(real_data, "bang", _with_poses(rec, p))
    lane0 = bm.walls.x == 0
    assert into.wall_hit[lane0].all() and not into.wall_hit[~lane0].any()
    p[:, 0, 1] = 1.2  # crouched below the walls' bottom (0.1 + 1.2 + 0.11 m)
    below = sim(real_data, "bang", _with_poses(rec, p))
    assert below.wall_hits == 0 and below.wall_frames == 0
