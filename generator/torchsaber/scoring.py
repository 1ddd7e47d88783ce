"""The game's points: per-note cut score and the full score with the combo multiplier.

Rules (decompiled game via SimSaber / py-bsor's scorer, BSMG wiki; GAME-FACTS.md "Cutting and scoring"):

* accuracy = round(15 · (1 − clamp(d / 0.3 m, 0, 1))), d = distance from the cut plane to the note centre;
* normal note = round(70 · pre) + round(30 · post) + accuracy (max 115);
  arc head (the game's SliderHead): the post rating is granted in full (30);
  chain head (BurstSliderHead): round(70 · pre) + accuracy, no post rating (max 85);
  chain link (BurstSliderElement): a fixed 20 when cut (no accuracy);
* multiplier: levels 1, 2, 4, 8; each good cut adds one to the progress and, on reaching 2 × level,
  doubles the level (so: 1 note ×1, then 4 ×2, 8 ×4, the rest ×8); a note scores at the level reached
  *after* its own increment; a miss, bad cut, bomb hit or head-into-wall halves the level (not below 1)
  and resets the progress.

Rounding is to nearest, halves to even, as Unity's Mathf.RoundToInt (exact halves practically never occur
with float ratings; py-bsor rounds halves up). With it the recorded score of every shared replay is
reproduced exactly from its recorded ratings (tests/test_torchsaber_scoring.py).
"""

from __future__ import annotations

import numpy as np
import torch

from generator.beatmap.types import KIND_ARC_HEAD, KIND_CHAIN_HEAD, KIND_CHAIN_LINK, KIND_NORMAL
from generator.torchsaber.types import OUTCOME_BAD, OUTCOME_GOOD, OUTCOME_MISS

MAX_PRE_POINTS = 70
MAX_POST_POINTS = 30
MAX_ACC_POINTS = 15
ACC_DISTANCE = 0.3  # metres: 0 accuracy points at or beyond
CHAIN_LINK_POINTS = 20
MAX_MULTIPLIER = 8
_KINDS = (KIND_NORMAL, KIND_CHAIN_HEAD, KIND_CHAIN_LINK, KIND_ARC_HEAD)


def _t(x, like: torch.Tensor | None = None, dtype=torch.float64) -> torch.Tensor:
    dev = like.device if like is not None else None
    return torch.as_tensor(np.asarray(x) if not torch.is_tensor(x) else x, device=dev).to(dtype)


def accuracy_points(cut_distance) -> torch.Tensor:
    """Accuracy points (…,) long in 0..15 from the cut's distance to the note centre in metres."""
    d = _t(cut_distance)
    return torch.round(MAX_ACC_POINTS * (1.0 - (d / ACC_DISTANCE).clamp(0.0, 1.0))).long()


def max_note_points(kind) -> torch.Tensor:
    """The most a note of each kind can score: 115 normal / arc head, 85 chain head, 20 chain link."""
    k = _t(kind, dtype=torch.long)
    _check_kinds(k)
    full = MAX_PRE_POINTS + MAX_POST_POINTS + MAX_ACC_POINTS
    out = torch.full_like(k, full)
    out = torch.where(k == KIND_CHAIN_HEAD, torch.full_like(k, MAX_PRE_POINTS + MAX_ACC_POINTS), out)
    return torch.where(k == KIND_CHAIN_LINK, torch.full_like(k, CHAIN_LINK_POINTS), out)


def _check_kinds(k: torch.Tensor) -> None:
    if k.numel() and not torch.isin(k, torch.tensor(_KINDS, device=k.device)).all():
        bad = sorted(set(k[~torch.isin(k, torch.tensor(_KINDS, device=k.device))].tolist()))
        raise ValueError(f"unknown note kind(s) {bad}; expected KIND_* from generator.beatmap.types")


def note_points(pre, post, cut_distance, kind) -> torch.Tensor:
    """Points (…,) long of good cuts: rounded 70·pre + rounded 30·post + accuracy, by note kind.

    pre/post are the game's ratings (clamped to [0, 1] here, as the game does); ``kind`` KIND_* values
    (broadcast). NaN ratings or distances (no cut) raise: pass only good cuts, or mask first."""
    pre, post, dist = _t(pre), _t(post), _t(cut_distance)
    k = _t(kind, dtype=torch.long)
    _check_kinds(k)
    pre, post, dist, k = torch.broadcast_tensors(pre, post, dist, k)
    ck = k != KIND_CHAIN_LINK
    if torch.isnan(torch.where(ck, pre + post + dist, torch.zeros_like(pre))).any():
        raise ValueError("note_points got NaN pre/post/cut_distance for a scoring note")
    p70 = torch.round(MAX_PRE_POINTS * torch.nan_to_num(pre).clamp(0.0, 1.0)).long()
    p30 = torch.round(MAX_POST_POINTS * torch.nan_to_num(post).clamp(0.0, 1.0)).long()
    p30 = torch.where(k == KIND_ARC_HEAD, torch.full_like(p30, MAX_POST_POINTS), p30)
    p30 = torch.where(k == KIND_CHAIN_HEAD, torch.zeros_like(p30), p30)
    acc = accuracy_points(torch.nan_to_num(dist, nan=ACC_DISTANCE))
    return torch.where(ck, p70 + p30 + acc, torch.full_like(p70, CHAIN_LINK_POINTS))


def combo_multipliers(positive) -> np.ndarray:
    """Multiplier (E,) int applied to each event of a time-ordered sequence (True = good cut).

    Negative events get the level after their drop (they score nothing). Vectorised within each
    unbroken run of good cuts: a run starting at level L reaches 2L after 2L cuts, 4L after 2L+4L, …
    so only the runs (one per miss / bad cut / bomb / wall, plus one) are visited in Python."""
    pos = np.asarray(positive, bool)
    mult = np.zeros(pos.shape[0], np.int64)
    neg = np.flatnonzero(~pos)
    level, start = 1, 0
    for stop in list(neg) + [pos.shape[0]]:
        n = stop - start
        if n > 0:
            i = np.arange(1, n + 1)  # i-th good cut of the run, counted after its increment
            lv = np.full(n, level, np.int64)
            need, cum, cur = 0, 0, level
            while cur < MAX_MULTIPLIER:
                need = 2 * cur
                cum += need
                cur *= 2
                lv[i >= cum] = cur
            mult[start:stop] = lv
            level = int(lv[-1])
        if stop < pos.shape[0]:
            level = max(1, level // 2)
            mult[stop] = level
        start = stop + 1
    return mult


def game_score(outcome, pre, post, cut_distance, kind, note_time, bomb_hit_time=(), wall_hit_time=()) -> int:
    """The game's full score of one play (no modifiers).

    Args:
        outcome: (N,) OUTCOME_GOOD / OUTCOME_BAD / OUTCOME_MISS per note (generator.torchsaber.types).
        pre, post, cut_distance: (N,) ratings in [0, 1] and metres (ignored where not good).
        kind: (N,) KIND_* per note.
        note_time: (N,) seconds that order the events — the cut time where known (the multiplier a note
            gets depends on the events before its cut), else the note's time.
        bomb_hit_time: (M,) seconds of each bomb hit; wall_hit_time: (W,) seconds the head entered a wall.
            Each drops the multiplier once. A bomb/wall at the same time as a note counts after it.
    Returns:
        int score.
    """
    out = np.asarray(outcome, np.int64).reshape(-1)
    return int(
        game_scores(
            out[None],
            *(np.asarray(a, np.float64).reshape(1, -1) for a in (pre, post, cut_distance)),
            kind,
            np.asarray(note_time, np.float64).reshape(1, -1),
            [bomb_hit_time],
            [wall_hit_time],
        )[0]
    )


def game_scores(outcome, pre, post, cut_distance, kind, note_time, bomb_hit_times, wall_hit_times) -> np.ndarray:
    """:func:`game_score` of C plays of one map at once (C,) int64: ``outcome, pre, post, cut_distance,
    note_time`` (C, N), ``kind`` (N,), ``bomb_hit_times`` and ``wall_hit_times`` C sequences of times. The good
    cuts' points of every play come from one :func:`note_points` call (elementwise: the same ints as play by
    play); the combo walks stay per play."""
    out = np.asarray(outcome, np.int64)
    if out.ndim != 2:
        raise ValueError("outcome must be (C, N)")
    C, n = out.shape
    if not np.isin(out, (OUTCOME_GOOD, OUTCOME_BAD, OUTCOME_MISS)).all():
        raise ValueError("outcome must hold OUTCOME_GOOD / OUTCOME_BAD / OUTCOME_MISS values")
    pre, post, dist, nt = (np.asarray(a, np.float64) for a in (pre, post, cut_distance, note_time))
    kind = np.asarray(kind, np.int64).reshape(-1)
    if any(a.shape != (C, n) for a in (pre, post, dist, nt)) or kind.shape[0] != n:
        raise ValueError("outcome, pre, post, cut_distance, kind and note_time must all have length N")
    if len(bomb_hit_times) != C or len(wall_hit_times) != C:
        raise ValueError("bomb_hit_times and wall_hit_times need one sequence per play")
    good = out == OUTCOME_GOOD
    pts = np.zeros((C, n), np.int64)
    if good.any():
        pts[good] = note_points(pre[good], post[good], dist[good], np.broadcast_to(kind, (C, n))[good]).numpy()
    return np.array(
        [_combo_total(good[c], pts[c], nt[c], bomb_hit_times[c], wall_hit_times[c]) for c in range(C)], dtype=np.int64
    ).reshape(C)


def _combo_total(good: np.ndarray, pts: np.ndarray, nt: np.ndarray, bomb_hit_time, wall_hit_time) -> int:
    """One play's notes' points times their combo multipliers, events in time order (notes before bombs and
    walls at ties; each bomb or wall hit drops the multiplier once)."""
    n = good.shape[0]
    other = np.concatenate(
        [np.asarray(bomb_hit_time, np.float64).reshape(-1), np.asarray(wall_hit_time, np.float64).reshape(-1)]
    )
    t = np.concatenate([nt, other])
    positive = np.concatenate([good, np.zeros(other.shape[0], bool)])
    points = np.concatenate([pts, np.zeros(other.shape[0], np.int64)])
    order = np.lexsort((np.arange(t.shape[0]) >= n, t))  # by time; notes before bombs/walls at ties
    mult = combo_multipliers(positive[order])
    return int((mult * points[order]).sum())


def max_game_score(n_notes) -> int:
    """Best possible score: ``n_notes`` normal notes (an int), or a time-ordered array of KIND_* values.

    For n ≥ 14 normal notes this is 115 · (1 + 2·4 + 4·8 + 8·(n − 13))."""
    if np.ndim(n_notes) == 0:
        n = int(n_notes)
        if n < 0:
            raise ValueError(f"n_notes must be ≥ 0, got {n}")
        kinds = np.full(n, KIND_NORMAL, np.int64)
    else:
        kinds = np.asarray(n_notes, np.int64).reshape(-1)
    if kinds.shape[0] == 0:
        return 0
    mult = combo_multipliers(np.ones(kinds.shape[0], bool))
    return int((mult * max_note_points(kinds).numpy()).sum())
