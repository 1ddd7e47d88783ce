"""Procedural Beat Saber maps: songs with several difficulties, built like real maps.

Difficulty drives density (notes/s), note jump speed and pattern vocabulary with ranges read off the
shared real maps (``/work/shared/data/maps``: Easy 0.8-2.5 nps at NJS 10-12 ... ExpertPlus 4.4-8.7 nps
at NJS 18-23). Within a level every map also gets a *style* (how streamy, jumpy, angled, dotted,
crossed-over, bomb- and wall-heavy it is, which hand carries more notes), so maps of one level differ
in *what* makes them hard; the players' traits (players.py) meet exactly these features.

Patterns follow the mapping conventions real maps use: each hand alternates down/up swings (parity
flow); doubles, streams (quarter-beat alternating runs), jumps across the grid, diagonal and angled
cuts, dots, crossovers, bomb resets (same-direction pairs with a bomb where the swing would continue),
dodge walls (one centre lane, the head steps aside) and crouch walls (across the top).

The generator walks the note sequence once per difficulty (a per-note Python loop is fine here: it is
a one-off build step, ~100 notes per map); every output is a plain ``MapSpec`` of arrays.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from generator.beatmap.jump import half_jump_beats

from .config import DIFFICULTIES

# Per-level ranges (index = difficulty level 0..4), from the shared real maps.
NPS_RANGE = ((0.8, 2.2), (1.6, 3.4), (2.6, 4.6), (3.4, 6.6), (4.6, 8.6))
NJS_RANGE = ((10.0, 12.0), (12.0, 14.0), (13.5, 16.0), (15.5, 18.5), (17.5, 23.0))
# Half-jump (reaction) time, s: the shared real maps give Easy 1.0–1.08, Normal 0.88, Hard 0.74, Expert 0.61–1.06
# and ExpertPlus 0.53–0.64 (jump rule of generator.beatmap.jump on their Info NJS and offsets).
REACTION_RANGE = ((0.9, 1.3), (0.8, 1.1), (0.65, 0.95), (0.55, 0.85), (0.45, 0.7))
GAPS = np.array([0.125, 0.25, 0.375, 0.5, 0.75, 1.0, 1.5, 2.0, 3.0, 4.0])  # beats between events

DOWN_FAMILY = (1, 6, 7)  # down, down-left, down-right
UP_FAMILY = (0, 4, 5)  # up, up-left, up-right


@dataclass
class MapSpec:
    """One difficulty of one procedural song, as arrays in file units (beats, lanes, layers)."""

    song: str
    difficulty: str
    level: int
    bpm: float
    njs: float
    offset: float
    duration: float  # song seconds
    style: dict = field(default_factory=dict)
    notes: dict = field(default_factory=dict)  # b, x, y, c, d, a
    bombs: dict = field(default_factory=dict)  # b, x, y
    walls: dict = field(default_factory=dict)  # b, x, y, d, w, h

    @property
    def map_id(self) -> str:
        return f"{self.song}-{self.difficulty}"


def sample_style(level: int, rng: np.random.Generator) -> dict:
    """Map style latents for one difficulty: what, besides density and speed, makes it hard."""
    lv = level / 4.0
    u = rng.random(12)
    # a map leans toward one pattern family (streams, jumps or tech/angles), as mappers' styles do
    fam = rng.dirichlet((0.6, 0.6, 0.6))
    return {
        "stars": float(u[0]),  # position within the level (0 easy end)
        "p_double": float(0.03 + 0.15 * u[1]),
        "p_stream": float((0.1 + 0.8 * lv) * min(1.0, 1.8 * fam[0])),  # fraction of sections that are streams
        "jumpiness": float(min(1.0, 2.0 * fam[1]) ** 0.8),  # lateral/vertical spread between notes
        "p_angle": float(0.03 + 0.8 * fam[2]),  # diagonal cuts
        "p_dot": float(0.15 * u[5] ** 2),
        "p_cross": float((0.02 + 0.12 * lv) * u[6]),  # crossovers
        "p_reset": float(0.08 * u[7] * (0.3 + lv)),  # bomb resets
        "dodge_rate": float(0.15 * u[8]),  # dodge walls per second
        "crouch_rate": float(0.08 * u[9]),  # crouch walls per second
        "right_share": float(np.clip(0.5 + 0.28 * (u[10] - 0.5), 0.3, 0.7)),  # hand balance
        "bomb_rate": float(0.2 * u[11] ** 2),  # loose bombs per second
    }


def _lane(hand: int, jump: float, cross: bool, rng: np.random.Generator) -> int:
    """Lane for a hand's note: inner lane by default, outer with jumpiness, other side on crossovers."""
    if cross:
        return 2 if hand == 0 else 1
    outer = rng.random() < 0.25 + 0.5 * jump
    return (0 if outer else 1) if hand == 0 else (3 if outer else 2)


def _layer(family: int, jump: float, rng: np.random.Generator) -> int:
    """Layer: down cuts sit low, up cuts low or middle; jumpiness moves notes to the top row."""
    r = rng.random()
    top = 0.05 + 0.55 * jump
    if family == 0:  # down
        return 2 if r < top * 0.6 else (1 if r < top * 0.6 + 0.15 + 0.2 * jump else 0)
    return 2 if r < top else (1 if r < top + 0.3 else 0)


def _direction(hand: int, family: int, style: dict, rng: np.random.Generator) -> tuple[int, int]:
    """Cut direction (0-8) and angle offset for a swing of this parity family (0 down, 1 up)."""
    r = rng.random()
    if r < style["p_dot"]:
        return 8, 0
    fam = DOWN_FAMILY if family == 0 else UP_FAMILY
    if rng.random() < style["p_angle"]:
        if rng.random() < 0.2:  # horizontal: down-family swings outward, up-family inward
            outward = 2 if hand == 0 else 3
            inward = 3 if hand == 0 else 2
            d = outward if family == 0 else inward
        else:
            # the natural diagonal for each hand: left hand cuts down-left / up-right, right the mirror
            nat = (6, 5) if hand == 0 else (7, 4)
            d = nat[family] if rng.random() < 0.75 else fam[2 if nat[family] == fam[1] else 1]
    else:
        d = fam[0]
    a = int(rng.choice((-15, 15))) if rng.random() < 0.1 * style["p_angle"] else 0
    return d, a


def generate_difficulty(song: str, level: int, bpm: float, duration: float, rng: np.random.Generator) -> MapSpec:
    """One difficulty of a song: its NJS, offset, style and objects (the draws in a fixed order: style, jump,
    notes and reset bombs, walls, loose bombs)."""
    style = sample_style(level, rng)
    njs, offset = _jump(level, bpm, style, rng)
    beats_per_s = bpm / 60.0
    start = float(np.ceil(1.6 * beats_per_s))  # first note after ~1.6 s: room for the jump-in
    end = (duration - 0.8) * beats_per_s
    (nb, nx, ny, nc, nd, na), (bb, bx, by) = _notes(level, style, start, end, beats_per_s, rng)
    nb_a = np.array(nb, dtype=np.float64)
    nx_a = np.array(nx, dtype=np.int64)
    ny_a = np.array(ny, dtype=np.int64)
    walls = _walls(nb_a, nx_a, ny_a, np.array(nc, dtype=np.int64), start, end, beats_per_s, style, rng)
    # loose bombs: cells no hand needs (top outer lanes) in quiet moments
    n_loose = rng.poisson(style["bomb_rate"] * duration)
    if n_loose and len(nb_a):
        tb = np.round(rng.uniform(start, end, n_loose) * 8) / 8
        far = np.min(np.abs(tb[:, None] - nb_a[None, :]), axis=1) > 0.3 * beats_per_s
        for tt in tb[far]:
            bb.append(float(tt))
            bx.append(int(rng.choice((0, 3))))
            by.append(2)
    order = np.argsort(np.array(bb, dtype=np.float64), kind="stable")
    return MapSpec(
        song=song,
        difficulty=DIFFICULTIES[level],
        level=level,
        bpm=bpm,
        njs=njs,
        offset=offset,
        duration=duration,
        style=style,
        notes={
            "b": nb_a,
            "x": nx_a,
            "y": ny_a,
            "c": np.array(nc, dtype=np.int64),
            "d": np.array(nd, dtype=np.int64),
            "a": np.array(na, dtype=np.int64),
        },
        bombs={
            "b": np.array(bb, dtype=np.float64)[order],
            "x": np.array(bx, dtype=np.int64)[order],
            "y": np.array(by, dtype=np.int64)[order],
        },
        walls=walls,
    )


def _jump(level: int, bpm: float, style: dict, rng: np.random.Generator) -> tuple[float, float]:
    """NJS and offset (beats) of a difficulty."""
    jlo, jhi = NJS_RANGE[level]
    njs = round(jlo + (jhi - jlo) * float(np.clip(0.3 * style["stars"] + 0.7 * rng.random(), 0, 1)), 2)
    # reaction time (half jump, s) from the level's real range, shorter on harder maps of the level; the
    # offset is what the game's jump rule needs to give it
    rlo, rhi = REACTION_RANGE[level]
    rt = rhi - (rhi - rlo) * float(np.clip(0.4 * style["stars"] + 0.6 * rng.random(), 0, 1))
    return njs, round(rt * bpm / 60.0 - half_jump_beats(bpm, njs, 0.0), 3)


def _notes(level: int, style: dict, start: float, end: float, beats_per_s: float, rng: np.random.Generator):
    """Colour notes (beats, lanes, layers, hands, directions, angles) in sections of one subdivision each, and the
    bombs of reset swings (beats, lanes, layers), as lists."""
    lo, hi = NPS_RANGE[level]
    nps_target = lo + (hi - lo) * style["stars"]
    event_rate = nps_target / (1.0 + style["p_double"])
    g_target = beats_per_s / event_rate
    min_hand_gap = 0.14 * (1.0 + 0.3 * (4 - level)) * beats_per_s  # same hand: ≥ 0.14 s (E+) … 0.31 s (Easy)
    notes = ([], [], [], [], [], [])
    bombs = ([], [], [])
    # per hand: last swing family (start as if the last swing was up → first is down), last time, last lane
    state = {"parity": [1, 1], "last_t": [-1e9, -1e9], "last_lane": [1, 2]}
    hand = int(rng.random() < style["right_share"])
    t = start
    while t < end:
        # one section: 4 or 8 beats at one subdivision
        sec_len = 4.0 if rng.random() < 0.5 else 8.0
        stream = rng.random() < style["p_stream"]
        g = np.exp(rng.normal(np.log(g_target * (0.5 if stream else 1.0)), 0.3))
        g = float(GAPS[np.argmin(np.abs(np.log(GAPS) - np.log(g)))])
        g = max(g, float(GAPS[np.searchsorted(GAPS, min_hand_gap / 2.0)]) if stream else g)
        sec_end = min(t + sec_len, end)
        while t < sec_end:
            if stream:
                hand = 1 - hand
            else:
                switch = rng.random() < 0.8
                hand = (1 - hand) if switch else hand
                if rng.random() < 0.25:  # hand balance: bias which hand plays
                    hand = int(rng.random() < style["right_share"])
            double = (not stream) and rng.random() < style["p_double"]
            placed = _place(
                t, (0, 1) if double else (hand,), double, style, state, min_hand_gap, beats_per_s, bombs, rng
            )
            for h, lane, layer, d, a in placed:
                for col, v in zip(notes, (t, lane, layer, h, d, a)):
                    col.append(v)
            t += g
    return notes, bombs


def _place(
    t: float,
    hands,
    double: bool,
    style: dict,
    state: dict,
    min_hand_gap: float,
    beats_per_s: float,
    bombs,
    rng: np.random.Generator,
) -> list:
    """The notes (hand, lane, layer, direction, angle) placed at beat ``t`` by ``hands``; a reset swing's bomb
    goes into ``bombs``; ``state`` (parity, last time and lane per hand) moves on."""
    parity, last_t, last_lane = state["parity"], state["last_t"], state["last_lane"]
    placed = []
    for h in hands:
        if (t - last_t[h]) < min_hand_gap:
            continue
        reset = (t - last_t[h]) > 1.0 * beats_per_s * 0.5 and rng.random() < style["p_reset"]
        family = parity[h] if reset else 1 - parity[h]
        cross = (not double) and rng.random() < style["p_cross"]
        lane = _lane(h, style["jumpiness"], cross, rng)
        if rng.random() > style["jumpiness"] and not cross:
            lane = last_lane[h] if rng.random() < 0.5 else lane  # stay put: flowing, not jumpy
        layer = _layer(family, style["jumpiness"], rng)
        d, a = _direction(h, family, style, rng)
        if reset and last_t[h] > 0:  # bomb where the swing would have continued
            bombs[0].append((last_t[h] + t) / 2.0)
            bombs[1].append(last_lane[h])
            bombs[2].append(0 if family == 0 else 2)
        placed.append((h, lane, layer, d, a))
        parity[h] = family
        last_t[h] = t
        last_lane[h] = lane
    if len(placed) == 2 and placed[0][1] == placed[1][1] and placed[0][2] == placed[1][2]:
        placed[0] = (0, max(0, placed[0][1] - 1)) + placed[0][2:]
    return placed


def _walls(nb, nx, ny, nc, start, end, beats_per_s, style, rng) -> dict:
    """Dodge walls (one centre lane, full height) and crouch walls (across the top); notes under a
    wall move out of its way (to the outer lane of their hand, or to the bottom row)."""
    wb, wx, wy, wd, ww, wh = [], [], [], [], [], []
    seconds = (end - start) / beats_per_s
    for kind, rate in (("dodge", style["dodge_rate"]), ("crouch", style["crouch_rate"])):
        for _ in range(rng.poisson(rate * seconds)):
            b0 = float(np.round(rng.uniform(start, end) * 4) / 4)
            dur = (
                float(np.round(rng.uniform(0.6, 1.6) * beats_per_s * 4) / 4)
                if kind == "dodge"
                else float(np.round(rng.uniform(0.4, 0.9) * beats_per_s * 4) / 4)
            )
            dur = max(dur, 0.25)
            under = (nb >= b0 - 0.25) & (nb <= b0 + dur + 0.25)
            if kind == "dodge":
                lane = int(rng.choice((1, 2)))
                wb.append(b0)
                wx.append(lane)
                wy.append(0)
                wd.append(dur)
                ww.append(1)
                wh.append(5)
                nx[under & (nx == lane)] = 0 if lane == 1 else 3
            else:
                wb.append(b0)
                wx.append(0)
                wy.append(2)
                wd.append(dur)
                ww.append(4)
                wh.append(3)
                ny[under] = 0
    # decorative side walls (no dodge needed)
    for _ in range(rng.poisson(0.05 * seconds)):
        b0 = float(np.round(rng.uniform(start, end) * 4) / 4)
        wb.append(b0)
        wx.append(int(rng.choice((0, 3))))
        wy.append(0)
        wd.append(2.0)
        ww.append(1)
        wh.append(5)
    order = np.argsort(np.array(wb, dtype=np.float64), kind="stable")
    return {
        k: np.array(v, dtype=np.float64 if k in ("b", "d") else np.int64)[order]
        for k, v in (("b", wb), ("x", wx), ("y", wy), ("d", wd), ("w", ww), ("h", wh))
    }


def generate_song(index: int, cfg, rng: np.random.Generator) -> list[MapSpec]:
    """A song (one map folder) with 1-5 consecutive difficulty levels."""
    song = f"m{index:05d}"
    bpm = float(rng.integers(100, 201))
    duration = float(np.round(rng.uniform(*cfg.song_seconds), 2))
    lo, hi = cfg.diffs_per_song
    k = int(rng.integers(lo, hi + 1))
    first = int(rng.integers(0, 5 - k + 1))
    return [generate_difficulty(song, lv, bpm, duration, rng) for lv in range(first, first + k)]
