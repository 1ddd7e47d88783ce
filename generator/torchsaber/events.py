"""Pair a map's notes with a replay's recorded note events (the game's verdicts), for agreement checks."""

from __future__ import annotations

import numpy as np

from generator.beatmap.types import Beatmap
from generator.replay.types import EVENT_BAD, EVENT_BOMB, EVENT_GOOD, EVENT_MISS, NoteEvents
from generator.torchsaber.types import OUTCOME_BAD, OUTCOME_GOOD, OUTCOME_MISS


def match_notes(beatmap: Beatmap, events: NoteEvents, tol: float = 2e-3) -> np.ndarray:
    """For each colour note (map order) the index of its recorded event, or −1.

    A note matches the nearest unused non-bomb event with the same line index, layer, colour and
    cut direction whose ``spawn_time`` is within ``tol`` seconds of the note's time.
    """
    n = beatmap.notes
    out = np.full(len(n), -1, dtype=np.int64)
    if len(events) == 0 or len(n) == 0:
        return out
    ids = events.note_id
    lane = (ids // 1000) % 10
    layer = (ids // 100) % 10
    col = (ids // 10) % 10
    cdir = ids % 10
    ok = events.event_type != EVENT_BOMB
    used = np.zeros(len(events), dtype=bool)
    order = np.argsort(events.spawn_time, kind="stable")
    st = events.spawn_time[order]
    for i in range(len(n)):  # one pass over notes; not a simulation hot path
        lo, hi = np.searchsorted(st, n.time[i] - tol), np.searchsorted(st, n.time[i] + tol, side="right")
        cand = order[lo:hi]
        cand = cand[
            ok[cand]
            & ~used[cand]
            & (lane[cand] == n.x[i])
            & (layer[cand] == n.y[i])
            & (col[cand] == n.color[i])
            & (cdir[cand] == n.direction[i])
        ]
        if cand.size:
            j = cand[np.argmin(np.abs(events.spawn_time[cand] - n.time[i]))]
            out[i] = j
            used[j] = True
    return out


def recorded_outcomes(beatmap: Beatmap, events: NoteEvents) -> tuple[np.ndarray, np.ndarray]:
    """(outcome (N,) OUTCOME_* or −1 if unmatched, matched event index (N,)) from a replay's events."""
    m = match_notes(beatmap, events)
    et = np.where(m >= 0, events.event_type[np.clip(m, 0, None)], -1)
    out = np.full(len(m), -1, dtype=np.int64)
    out[et == EVENT_GOOD] = OUTCOME_GOOD
    out[et == EVENT_BAD] = OUTCOME_BAD
    out[et == EVENT_MISS] = OUTCOME_MISS
    return out, m


def agreement(predicted: np.ndarray, recorded: np.ndarray) -> dict[str, float]:
    """Good-cut agreement and failure recall/precision over matched notes."""
    k = recorded >= 0
    p, r = predicted[k], recorded[k]
    pf, rf = p != OUTCOME_GOOD, r != OUTCOME_GOOD
    tp = int((pf & rf).sum())
    return {
        "n": int(k.sum()),
        "good_agreement": float(((p == OUTCOME_GOOD) == (r == OUTCOME_GOOD)).mean()) if k.any() else float("nan"),
        "failures_recorded": int(rf.sum()),
        "failures_predicted": int(pf.sum()),
        "recall": tp / int(rf.sum()) if rf.any() else float("nan"),
        "precision": tp / int(pf.sum()) if pf.any() else float("nan"),
    }
