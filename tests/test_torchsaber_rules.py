"""TorchSaber's constants against the game's cited values, its game rules on scripted swings, and the rule
checks on the shared replays (docs/TORCHSABER-RULES.md; the real-data tests skip when shared/data is absent).
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
import torch

from generator.beatmap import load_beatmap
from generator.replay import read_bsor
from generator.torchsaber import (
    OUTCOME_BAD,
    OUTCOME_GOOD,
    CutConfig,
    SimConfig,
    calibration,
    cuts,
    placement,
    rating,
    saber,
    scoring,
    simulate,
)
from generator.torchsaber.events import agreement, recorded_outcomes
from generator.torchsaber.rating import recorded_cut_ratings, recorded_note_centers, swing_agreement
from tests.test_torchsaber_core import idle_poses, make_map, note_xy, quat_x, run1, timeline

# the game's values, as cited in docs/TORCHSABER-RULES.md (decompiled game, SimSaber README)
GAME = {
    "direction_tolerance": 60.0,  # NoteBasicCutInfo.kCutAngleTolerance
    "min_speed": 2.0,  # speedOK = saberBladeSpeed > 2f
    "after": 0.15,  # NoteJump.kMissedTimeOffset
    "good_box": (0.8, 0.5, 1.0),  # SimSaber README (BeatLeader's measurements)
    "dot_box": (0.8, 0.8, 1.0),
    "good_box_z": -0.25,
    "bad_box": 0.4,
    "bomb_radius": 0.18,
    "swept": "game",  # NoteCutter.Cut → GeometryTools.ThreePointsToBox
    "note_motion": "end",
    "direction_frame": "full",  # noteTransform.InverseTransformVector(cutDirVec)
    "gate_good_box": True,  # HandleBigWasCutBySaber → HandleCut(allowBadCut: false)
}
# the game's rules that are off by default (they change the world's plays, no replay's)
GAME_OPT_IN = {"gate_speed": True, "z_dominance": 10.0}


def test_cut_defaults_are_the_games_values():
    cfg = CutConfig()
    assert {k: getattr(cfg, k) for k in GAME} == GAME
    game = cuts.game_rules()
    assert {k: getattr(game, k) for k in GAME} == GAME
    assert {k: getattr(game, k) for k in GAME_OPT_IN} == GAME_OPT_IN  # GetBasicCutInfo's along-z flag: 10
    assert not cfg.gate_speed and math.isinf(cfg.z_dominance)
    assert saber.BLADE_LENGTH == 1.0  # SimSaber Saber.py: top = handle + (0, 0, 1)
    assert placement.LOOK_HEAD_Y_PULL == 0.8  # NoteJump: Lerp(head.y, note.y, 0.8f)


def test_rating_and_scoring_constants_are_the_games_values():
    assert (rating.BEFORE_CUT_FULL_DEG, rating.AFTER_CUT_FULL_DEG) == (100.0, 60.0)
    assert rating.MAX_SWING_DURATION == 0.4
    assert (rating.NORMAL_TOLERANCE_DEG, rating.NORMAL_MAX_DEG) == (75.0, 90.0)
    assert (scoring.MAX_PRE_POINTS, scoring.MAX_POST_POINTS, scoring.MAX_ACC_POINTS) == (70, 30, 15)
    assert (scoring.ACC_DISTANCE, scoring.CHAIN_LINK_POINTS, scoring.MAX_MULTIPLIER) == (0.3, 20, 8)
    assert (calibration.GAME_SPEED_CAP, calibration.GAME_SPEED_UP, calibration.GAME_SPEED_DOWN) == (100.0, 24.0, 2.0)


def _contacts(dir_dev: float, speed: float) -> cuts.Contacts:
    one = torch.ones(1, 1, 1)
    return cuts.Contacts(
        one.bool(), one.bool(), one.long(), one.long(), one * dir_dev, one * speed, torch.zeros(1, 1, 1, 3)
    )


def test_direction_and_speed_thresholds_are_strict_as_the_games():
    cfg = CutConfig()
    assert bool(cuts.good_cuts(_contacts(59.9, 2.1), cfg))
    assert not bool(cuts.good_cuts(_contacts(60.0, 2.1), cfg))  # −90 − 60 < angle < −90 + 60
    assert not bool(cuts.good_cuts(_contacts(59.9, 2.0), cfg))  # bladeSpeed > 2


def _push(t, x, y, t_cut, drop_per_metre):
    """The right blade held upright below the note and pushed forward through it (+z), sinking
    ``drop_per_metre`` m per metre forward: the tip moves along the note's depth. The head is right in
    front of the note, so the note does not turn (its look-at) and its depth is the world's z."""
    p = idle_poses(t)
    p[:, 0, :2] = (x, y)
    m = np.abs(t - t_cut) <= 0.15
    z = -1.3 + (t[m] - (t_cut - 0.15)) / 0.3 * 1.6
    p[m, 2, :3] = np.stack([np.full(m.sum(), x), y - 0.5 - drop_per_metre * (z + 1.3), z], -1)
    p[m, 2, 3:] = quat_x(np.full(m.sum(), -math.pi / 2))  # +z → +y: blade points up
    return p


def test_a_tip_moving_along_the_notes_depth_has_no_direction():
    """GetBasicCutInfo: a tip step ten times longer along the note's z than across it has no direction
    (90° off), so an arrow note pushed into from the front is a bad cut; the same push sinking five times
    faster moves along the arrow (down) and cuts well. Without the rule (the default) both are good."""
    t = timeline()
    bm = make_map(notes=[(1.5, 2, 0, 1, 1)])  # blue down arrow, lane 2, layer 0
    x, y = note_xy(2, 0)
    game = SimConfig(cut=cuts.game_rules())
    assert run1(bm, _push(t, x, y, 1.5, 0.2), t, game).outcome.tolist() == [OUTCOME_GOOD]
    assert run1(bm, _push(t, x, y, 1.5, 0.05), t, game).outcome.tolist() == [OUTCOME_BAD]
    assert run1(bm, _push(t, x, y, 1.5, 0.05), t).outcome.tolist() == [OUTCOME_GOOD]


def test_the_good_cut_box_takes_only_fast_cuts():
    """A swing along the arrow but below the speed bar goes through the big box without a cut (the game's
    big box takes good cuts only) and registers later, in the bad-cut cube."""
    from tests.test_torchsaber_core import swing

    t = timeline()
    bm = make_map(notes=[(1.5, 2, 0, 1, 1)])
    x, y = note_xy(2, 0)
    p = swing(idle_poses(t), t, 2, 1.5, x, y)
    slow = CutConfig(min_speed=50.0)
    gated = run1(bm, p, t, SimConfig(cut=replace(slow, gate_speed=True)))
    ungated = run1(bm, p, t, SimConfig(cut=slow))
    assert gated.outcome.tolist() == ungated.outcome.tolist() == [OUTCOME_BAD]
    assert gated.cut_time[0] > ungated.cut_time[0]


def test_game_blade_speed_follows_the_games_smoothing():
    """Lerp toward the tip speed at Δt·24 going up, Δt·2 going down, capped at 100 m/s."""
    t = np.arange(0, 1.0, 0.01)
    tip = np.zeros((t.size, 3))
    tip[:, 0] = np.where(t < 0.5, 5.0 * t, 2.5)  # 5 m/s for 0.5 s, then still
    s = calibration.game_blade_speed(t, tip)
    assert s[1] == pytest.approx(5.0 * 0.24)  # first step: Lerp(0, 5, 0.01·24)
    assert 4.9 < s[49] < 5.0  # risen close to 5
    assert s[60] == pytest.approx(s[50] * 0.98**10, rel=1e-9)  # decays by Lerp(s, 0, 0.01·2) per frame
    tip[:, 0] = 10.0 * t * 100  # 1 000 m/s: counted as 100
    assert calibration.game_blade_speed(t, tip)[-1] == pytest.approx(100.0, rel=1e-6)


# ----------------------------------------------------------------------------- the shared replays

READABLE_SPEEDS = ["as-it-was-normal", "bang-normal", "naughty-little-demon-easy", "jungle-fury-expertplus"]
_CACHE: dict = {}


def _rec(real_data, stem):
    if stem not in _CACHE:
        _CACHE[stem] = read_bsor(real_data / "replays" / f"{stem}.bsor")
    return _CACHE[stem]


@pytest.mark.parametrize("stem", READABLE_SPEEDS)
def test_recorded_saber_speeds_are_the_games_smoothed_tip_speed_of_a_1m_blade(real_data, stem):
    rec = _rec(real_data, stem)
    e = calibration.speed_residuals(rec, saber.BLADE_LENGTH)
    assert e.size >= 20
    assert np.abs(e).mean() < 0.05  # measured 0.004-0.028 m/s
    assert np.abs(calibration.speed_residuals(rec, 1.1)).mean() > 1.0  # measured 1.96-2.97


@pytest.mark.parametrize("stem", READABLE_SPEEDS + ["king-for-a-day-expertplus"])
def test_recorded_direction_flags_follow_the_60_degree_rule(real_data, stem):
    mis, n = calibration.direction_flag_mismatches(_rec(real_data, stem), CutConfig().direction_tolerance)
    assert n >= 19 and mis == 0


@pytest.mark.parametrize("stem", READABLE_SPEEDS + ["king-for-a-day-expertplus"])
def test_the_contact_window_covers_every_recorded_cut(real_data, stem):
    """The game cut every note within ``reach`` of its arrival depth and before the 0.15 s miss."""
    rec = _rec(real_data, stem)
    ev = rec.events
    idx = calibration.valid_cuts(rec)
    good = idx[ev.event_type[idx] == 0]
    assert recorded_note_centers(ev)[good, 2].max() - placement.Z_ARRIVE < 0.6 * CutConfig().reach  # ≤ 1.21 m
    assert (ev.event_time - ev.spawn_time)[idx].max() < CutConfig().after  # ≤ 0.08 s


def test_note_speed_fit_recovers_a_known_njs(real_data):
    rec = _rec(real_data, "king-for-a-day-expertplus")
    bm = load_beatmap(real_data / "maps" / "king-for-a-day", "ExpertPlus")
    assert calibration.fit_note_speed(rec) == pytest.approx(bm.njs, abs=0.05)  # measured 23.001 for 23


def test_held_out_jungle_fury_keeps_the_figures(real_data):
    """Jungle-fury (map not shared; notes rebuilt from its events) was never used to choose a rule."""
    rec = _rec(real_data, "jungle-fury-expertplus")
    njs = calibration.fit_note_speed(rec)
    bm = calibration.beatmap_from_events(rec, njs)
    assert calibration.cut_centre_residuals(bm, rec).mean() < 0.002  # measured 0.26 mm
    res = simulate(bm, rec, device="cpu")
    game = simulate(bm, rec, device="cpu", config=SimConfig(cut=cuts.game_rules()))
    assert (game.outcome == res.outcome).all()  # the opt-in rules change nothing
    rec_out, m = recorded_outcomes(bm, rec.events)
    a = agreement(res.outcome, rec_out)
    assert a["failures_recorded"] == 4
    assert a["good_agreement"] >= 0.99 and a["recall"] >= 0.9 and a["precision"] >= 0.8  # measured 1.0 / 1.0 / 1.0
    both = (rec_out == OUTCOME_GOOD) & (res.outcome == OUTCOME_GOOD)
    ours = 70 * res.pre[both] + 30 * res.post[both]
    game = 70 * np.clip(rec.events.pre[m[both]], 0, 1) + 30 * np.clip(rec.events.post[m[both]], 0, 1)
    assert np.abs(ours - game).mean() <= 1.0  # measured 0.036


@pytest.mark.parametrize("stem", ["bang-normal", "jungle-fury-expertplus", "king-for-a-day-expertplus"])
def test_the_games_blade_starts_at_the_controller(real_data, stem):
    """The swing plane of each frame runs through the blade's bottom and the previous midpoint; the
    recorded ratings follow it only with the bottom at the controller (measured MAE 0.003-0.005 points,
    0.02-0.06 with the bottom 0.1 m up the blade)."""
    rec = _rec(real_data, stem)
    at_hilt = swing_agreement(recorded_cut_ratings(rec))["mae"]
    moved = swing_agreement(recorded_cut_ratings(rec, bottom=0.1))["mae"]
    assert at_hilt < 0.01 and moved > 3 * at_hilt


def test_blade_start_is_the_one_rule_fitted_on_king(real_data):
    """The game's cut box spans the whole blade (blade_start 0); 0.2 is kept because 0 loses two of
    king-for-a-day's 13 failures (recall 0.85 < 0.9), see docs/TORCHSABER-RULES.md."""
    rec = _rec(real_data, "king-for-a-day-expertplus")
    bm = load_beatmap(real_data / "maps" / "king-for-a-day", "ExpertPlus")
    rec_out, _ = recorded_outcomes(bm, rec.events)
    hilt = simulate(bm, rec, device="cpu", config=SimConfig(cut=CutConfig(blade_start=0.0)))
    assert (
        agreement(hilt.outcome, rec_out)["recall"]
        < 0.9
        <= agreement(simulate(bm, rec, device="cpu").outcome, rec_out)["recall"]
    )


def test_the_game_tests_each_note_where_it_stands_on_the_frame(real_data):
    """NoteCutter.Cut runs each frame against the notes' current poses: a note one frame stale
    (``note_motion="start"``) breaks the held-out replay's figures (measured 99.09 %, precision 0.18)."""
    rec = _rec(real_data, "jungle-fury-expertplus")
    bm = calibration.beatmap_from_events(rec, calibration.fit_note_speed(rec))
    rec_out, _ = recorded_outcomes(bm, rec.events)
    stale = agreement(
        simulate(bm, rec, device="cpu", config=SimConfig(cut=CutConfig(note_motion="start"))).outcome, rec_out
    )
    assert stale["precision"] < 0.8 and stale["good_agreement"] < 0.995
