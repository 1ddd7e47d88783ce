"""Which saber touches which note first, and how: the per-note cut events, batched.

Shapes: ``J`` time rows (jobs with their own frame times), ``C`` candidates sharing those times,
``M`` objects, ``W`` frames of each object's band (the frames while it is within reach), ``K``
points along each blade. Each note is only tested on its own band of frames (a windowed gather), so
the work is O(notes × band) instead of O(notes × frames). Inside, vectors are stored components first
with candidates innermost — (3, J, M, W, C) — so each band gather copies whole candidate rows and every
per-component step runs on contiguous arrays (:mod:`generator.torchsaber.vec`).

Rules (GAME-FACTS.md, checked against the replays' verdicts):

* What a blade covers between two frames is the game's own cut volume (``swept="game"``, default): the
  game's ``NoteCutter.Cut`` builds ``GeometryTools.ThreePointsToBox(top now, bottom now, midpoint of the
  previous blade)`` — a zero-thickness rectangle along the current blade, as wide as the previous
  blade's midpoint lies from it — and overlaps it with the note colliders. It is tested as ``keypoints``
  segments across that rectangle (from 0.2 of the blade to the tip), the blade itself and the far edge.
  ``swept="quad"`` instead sweeps each keypoint along its straight path from the previous frame (the
  earlier model: it reaches farther at the tip and less near the hilt, and on king-for-a-day misses two
  good cuts and cuts one note too early — precision 0.75 instead of 0.81, recall 0.92 instead of 1.0).
  The note moves (and turns toward the head) from frame to frame; each frame's volume is tested in the
  note's own frame at that (later) frame (``note_motion="end"``, as the game tests once per frame), or,
  for ``"quad"``, with the note moving along during the sweep (``"relative"``). On the replays "end"
  matches the game's collision frame and swing ratings better (benchmarks/RESULTS.md).
* The saber of the note's colour cuts it when it touches the good-cut box (0.8 × 0.5 × 1.0 m, dots
  0.8 × 0.8 × 1.0, centred 0.25 m toward the player) while its tip moves along the arrow, or when it
  touches the 0.4 m bad-cut cube at the centre whichever way it moves; the other saber only through
  the bad-cut cube. The earlier contact wins. (Without this gate a back-swing through the big box
  makes false bad cuts: 10 on bang-normal, where the game has none.)
* A cut by the right saber is good when the tip moves less than ``direction_tolerance`` off the arrow
  (any direction for dots; with ``z_dominance``, a tip moving along the note's depth has none) at more
  than ``min_speed``; otherwise, or by the wrong saber, it is bad. The good-cut box only takes cuts in
  the arrow's direction (with ``gate_speed`` also fast enough: the game's big box takes good cuts only).
  No contact within the band → miss. ``game_rules()`` turns on the two game rules that are off by
  default (they change no shared replay's verdict but ~2 % of the synthetic world's). The game's speed
  is the tip's speed smoothed over frames (``calibration.game_blade_speed``); here it is the contact
  sweep's own, which agrees with the game's verdict on every shared replay (none recorded a speed under
  13 m/s). Where each constant comes from: ``docs/TORCHSABER-RULES.md``.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, replace

import torch

from generator.torchsaber import vec
from generator.torchsaber.collide import segment_boxes, segment_sphere
from generator.torchsaber.placement import Tracks, look_angles, note_frame_matrix, positions

_NONE = 1 << 30
GAME_Z_DOMINANCE = 10.0  # GetBasicCutInfo: a tip step this many times longer along the note's z than along
# its x and its y has no cut direction (decompiled game; docs/TORCHSABER-RULES.md)
_CULL_MARGIN = 1e-3  # m: rectangle bounds this close to a box still get the exact test


@dataclass(frozen=True)
class CutConfig:
    """Geometry and thresholds of cutting (defaults: the game's, except ``blade_start`` and the two rules
    :func:`game_rules` turns on; docs/TORCHSABER-RULES.md gives each one's source)."""

    keypoints: int = 5  # points along each blade (≥ 5), plus the blade segment itself
    blade_start: float = 0.2  # first keypoint, as a fraction of the hilt → tip segment.
    # FITTED on king-for-a-day alone: the game's box spans the
    # whole blade (0, SimSaber), which costs king 2 of its 13
    # failures (docs/TORCHSABER-RULES.md)
    blade_end: float = 1.0  # last keypoint (fraction; > 1 lengthens the blade)
    direction_tolerance: float = 60.0  # degrees either side of the arrow (kCutAngleTolerance)
    min_speed: float = 2.0  # m/s of the tip at the cut (speedOK = bladeSpeed > 2)
    reach: float = 2.4  # m: a note is tested from this far before its arrival depth
    # (a bound: the shared replays cut notes at most 1.21 m before)
    after: float = 0.15  # s: ... until this long after its time (NoteJump.kMissedTimeOffset)
    good_box: tuple[float, float, float] = (0.8, 0.5, 1.0)
    dot_box: tuple[float, float, float] = (0.8, 0.8, 1.0)
    good_box_z: float = -0.25  # box centre, toward the player
    bad_box: float = 0.4
    note_motion: str = "end"  # "end": each sweep meets the note where it stands at the
    # later frame (the game's per-frame test; best on the replays);
    # "relative": the note moves along during the sweep; "start":
    # the note one frame stale (ablation: far worse on king and
    # jungle-fury)
    sweep: bool = True  # sweep the keypoints between frames (False: ablation)
    swept: str = "game"  # the volume a blade covers between frames: "quad" (each
    # keypoint's straight path) or "game" (the game's NoteCutter box:
    # the rectangle spanned by the blade now and the perpendicular
    # to the previous blade's midpoint, GeometryTools.ThreePointsToBox)
    gate_good_box: bool = True  # the good-cut box only takes cuts in the right direction
    gate_speed: bool = False  # ... and faster than min_speed: the game's rule (its big box
    # takes good cuts only). Off by default until the world is
    # rebuilt: it changes ~2 % of world verdicts, no replay's
    z_dominance: float = math.inf  # a tip step this many times longer along the note's z than
    # across it has no direction (90° off): the game's is
    # GAME_Z_DOMINANCE; off (inf) by default for the same reason
    direction_frame: str = "full"  # judge the swing direction in the note's frame with its
    # look-at turn ("full", agrees best) or only rolled ("roll")
    bomb_radius: float = 0.18
    chunk_elements: int = 3_000_000  # bound on a chunk's largest tensor (elements)


def game_rules(cfg: CutConfig | None = None) -> CutConfig:
    """``cfg`` (default: the defaults) with every game rule on, including the two that are off by default
    because they change the world's plays (``gate_speed``, ``z_dominance``; docs/TORCHSABER-RULES.md)."""
    return replace(cfg or CutConfig(), gate_speed=True, z_dominance=GAME_Z_DOMINANCE)


def frame_band(
    obj_time: torch.Tensor, times: torch.Tensor, before: float, after: float
) -> tuple[torch.Tensor, torch.Tensor]:
    """Frame indices (J, M, W+1) around each object's time and their validity.

    ``times`` (J, F) float64 sorted; the band starts one frame before ``obj_time − before`` so that
    the first sweep reaches into the window, and ends at the last frame ≤ ``obj_time + after``.
    """
    J, F = times.shape
    t = obj_time.to(times.dtype)
    lo = torch.searchsorted(times, (t - before).expand(J, -1).contiguous()) - 1
    hi = torch.searchsorted(times, (t + after).expand(J, -1).contiguous(), right=True)  # exclusive
    lo = lo.clamp(min=0)
    hi = hi.clamp(max=F)
    width = int((hi - lo).max().item()) if lo.numel() else 1
    width = max(width, 2)
    idx = lo.unsqueeze(-1) + torch.arange(width, device=times.device)
    valid = idx < hi.unsqueeze(-1)
    return idx.clamp(max=F - 1), valid


def _gather_frames(x: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """x (J, C, F, ...) at idx (J, M, W) → (J, M, W, C, ...)."""
    J = x.shape[0]
    xj = x.transpose(1, 2).contiguous()  # (J, F, C, ...); indexing a strided view is slow
    jj = torch.arange(J, device=x.device).view(J, 1, 1)
    return xj[jj, idx]


def _first(hit: torch.Tensor, s: torch.Tensor, dim: int) -> tuple[torch.Tensor, torch.Tensor]:
    """First index along ``dim`` where ``hit``; ``_NONE`` when never. Also s at that index.

    (max along ``dim`` returns the first maximal index, so the first True of the 0/1 values.)"""
    any_, w = hit.to(torch.uint8).max(dim)
    w = torch.where(any_.bool(), w, _NONE)
    ws = w.clamp(max=hit.shape[dim] - 1).unsqueeze(dim)
    return w, torch.gather(s, dim, ws).squeeze(dim)


@dataclass(frozen=True)
class CutPoints:
    """Where each (J, C, M) cut happens, for the outcome tables (meaningful where ``Contacts.cut``)."""

    alpha: torch.Tensor  # float: where in the sweep (frame−1 → frame) the cut is, in [0, 1]
    hilt: torch.Tensor  # (…, 3) the contact saber's blade at the cut
    tip: torch.Tensor
    distance: torch.Tensor  # float m: note centre to the saber's cut plane


@dataclass(frozen=True)
class Contacts:
    """First contacts of each (J, C, M) note: which saber, at which sweep, and what the verdict reads.

    ``dir_dev`` and ``speed`` describe the note's-colour saber (the only one that can cut well): its tip
    (the last keypoint) over the contact sweep, so they are meaningful where ``right``."""

    cut: torch.Tensor  # bool: touched by a saber in its band
    right: torch.Tensor  # bool: by the saber of its colour (through the good-cut box)
    frame: torch.Tensor  # long: index (into the J row's frames) of the frame after the contact
    saber: torch.Tensor  # long: 0 left, 1 right
    dir_dev: torch.Tensor  # float degrees: tip motion vs arrow (0 for dots, 180 unless ``right``)
    speed: torch.Tensor  # float m/s of the tip
    centre: torch.Tensor  # (…, 3) note centre at ``frame``
    points: CutPoints | None = None  # where the cuts are; only from note_contacts(..., cut_points=True)


def good_cuts(c: Contacts, cfg: CutConfig) -> torch.Tensor:
    """Which contacts (J, C, M) are good cuts: by the note's-colour saber, its tip less than
    ``direction_tolerance`` off the arrow and faster than ``min_speed`` (both strict, as the game's
    ``NoteBasicCutInfoHelper.GetBasicCutInfo``)."""
    return c.right & (c.dir_dev < cfg.direction_tolerance) & (c.speed > cfg.min_speed)


def note_contacts(
    tr: Tracks,
    colour: torch.Tensor,
    dot: torch.Tensor,
    hilt: torch.Tensor,
    tip: torch.Tensor,
    head: torch.Tensor,
    times: torch.Tensor,
    cfg: CutConfig,
    cut_points: bool = False,
    components_first: bool = False,
) -> Contacts:
    """First contacts of notes ``tr`` (fields (M,)) with sabers ``hilt``/``tip`` (J, C, F, 2, 3).

    ``colour``/``dot`` (M,); ``head`` (J, C, F, 3); ``times`` (J, F) float64. Returns (J, C, M) fields.
    ``components_first``: hilt/tip come as (3, 2, J, C, F) and head as (3, J, C, F)
    (:func:`generator.torchsaber.saber.saber_blades`).
    ``cut_points``: also find where each cut is (:class:`CutPoints`: cut time within the sweep, blade,
    distance), which only the outcome tables read; the verdicts and ratings do not need it, and a
    reward window is about 8 % faster without it.
    """
    if not components_first:
        hilt, tip, head = hilt.permute(4, 3, 0, 1, 2), tip.permute(4, 3, 0, 1, 2), head.permute(3, 0, 1, 2)
    J, C, F = hilt.shape[2:]
    M = len(tr)
    dev = hilt.device
    if M == 0:
        return _no_contacts(J, C, dev, cut_points)
    before = cfg.reach / tr.njs
    idx_all, valid_all = frame_band(tr.time, times, before, cfg.after)
    W1 = idx_all.shape[-1]
    K = max(int(cfg.keypoints), 2)
    per_note = W1 * C * 2 * (K + 1) * 3
    step = max(1, int(cfg.chunk_elements // max(per_note, 1)))
    sk = torch.linspace(cfg.blade_start, cfg.blade_end, K, device=dev)
    # components first, candidates innermost: (xyz, hilt | blade, saber, J·F, C) and (xyz, J·F, C). A band
    # is then one index_select of whole candidate rows, and every per-component step below runs on
    # contiguous arrays (torch's CPU kernels are many times slower on the strided xyz of (..., 3) arrays)
    blades = torch.stack([hilt, tip - hilt], 1).transpose(-1, -2).reshape(3, 2, 2 * J * F, C)
    heads = head.transpose(-1, -2).reshape(3, J * F, C)
    if step >= M:  # one chunk (a reward window): no slicing, no concatenation
        return _contacts_chunk(tr, colour, dot, idx_all, valid_all, blades, heads, times, sk, cfg, cut_points)
    outs = []
    for m0 in range(0, M, step):
        sl = slice(m0, min(M, m0 + step))
        outs.append(
            _contacts_chunk(
                tr.take(torch.arange(sl.start, sl.stop, device=dev)),
                colour[sl],
                dot[sl],
                idx_all[:, sl],
                valid_all[:, sl],
                blades,
                heads,
                times,
                sk,
                cfg,
                cut_points,
            )
        )
    return _cat_contacts(outs)


def _no_contacts(J: int, C: int, dev: torch.device, cut_points: bool) -> Contacts:
    """The contacts of zero notes: (J, C, 0) fields."""
    z = torch.zeros(J, C, 0, device=dev)
    zl, z3 = z.long(), torch.zeros(J, C, 0, 3, device=dev)
    points = CutPoints(z, z3, z3, z) if cut_points else None
    return Contacts(z.bool(), z.bool(), zl, zl, z, z, z3, points)


def _cat_contacts(parts: list[Contacts]) -> Contacts:
    """Chunks of notes' contacts joined along the note axis."""

    def cat(objs, cls):
        return cls(
            **{f: torch.cat([getattr(o, f) for o in objs], dim=2) for f in cls.__dataclass_fields__ if f != "points"}
        )

    points = cat([p.points for p in parts], CutPoints) if parts[0].points is not None else None
    return replace(cat(parts, Contacts), points=points)


@functools.lru_cache(maxsize=32)
def _box_constants(cfg: CutConfig, dev: torch.device) -> dict:
    """The note-frame boxes of ``cfg`` as (3, 1) bounds, and their prefilter spheres' radii (corner
    radius + 1 cm): made once per configuration and device, not on every call."""
    k = {}
    for name, size in (("good", cfg.good_box), ("dot", cfg.dot_box)):
        half = torch.tensor(size, dtype=torch.float64) / 2
        centre = torch.tensor([0.0, 0.0, cfg.good_box_z], dtype=torch.float64)
        k[f"{name}_lo"] = (centre - half).float().view(3, 1).to(dev)
        k[f"{name}_hi"] = (centre + half).float().view(3, 1).to(dev)
        k[f"{name}_r"] = float(torch.linalg.vector_norm(2 * half.float()) / 2 + 0.01)
    k["big_c"] = float(cfg.good_box_z)
    hb = cfg.bad_box / 2
    k["small_lo"], k["small_hi"] = torch.full((3, 1), -hb, device=dev), torch.full((3, 1), hb, device=dev)
    k["small_r"] = math.sqrt(3.0) * hb + 0.01
    # the small cube's sphere inside the big box's (|offset| + r_small ≤ r_big): then on the right saber's
    # rows the big sphere alone bounds both boxes and the prefilter is one sphere test per row
    k["nested"] = abs(k["big_c"]) + k["small_r"] <= min(k["good_r"], k["dot_r"])
    return k


def _contacts_chunk(tr, colour, dot, idx, valid, blades, heads, times, sk, cfg, cut_points) -> Contacts:
    """Contacts of one chunk of notes: the band's frames and the notes' frames there (:func:`_band_frames`), the
    box tests of both sabers (:func:`_box_hits`), the right saber's tip direction and speed
    (:func:`_tip_direction`), then the first contact per note and its verdict inputs (:func:`_first_contacts`)."""
    J, M, W1 = idx.shape
    b = _band_frames(tr, colour, idx, blades, heads, times)
    ok = (valid[..., :-1] & valid[..., 1:]).view(J, M, W1 - 1, 1)
    hits = _box_hits(b, dot, ok, sk, cfg)
    dev_deg, tip_speed = _tip_direction(b, dot, sk, cfg)
    return _first_contacts(tr, colour, dot, idx, b, hits, dev_deg, tip_speed, cfg, cut_points)


def _band_frames(tr, colour, idx, blades, heads, times) -> dict:
    """Per note and band frame: song times ``t`` (J, M, W1), both sabers' hilts ``hh`` and blades ``bb`` (3, 2J, M,
    W1, C: the note's colour first), the notes' centres (3, J, M, W1, C) and world→note matrices ``mt`` (3, 3, J, M,
    W1, C) — they follow the head — and the notes' roll (cos, sin)."""
    C = blades.shape[-1]
    J, M, W1 = idx.shape
    F = times.shape[1]
    dev = blades.device
    jj = torch.arange(J, device=dev).view(J, 1, 1)
    t = times[jj, idx]  # (J, M, W1) float64
    band = idx + jj * F  # (J, M, W1) into J·F
    hd = heads.index_select(1, band.reshape(-1)).view(3, J, M, W1, C)
    # the right-colour saber first (good box, small box), then the other one (small box only): rows
    # (3, 2J, M, W1, C) gathered at once from the (saber, J·F) columns
    right_saber = colour.long().view(1, 1, M, 1)
    sabers = torch.stack([right_saber, 1 - right_saber]).view(2, 1, M, 1)
    g = blades.index_select(2, (sabers * (J * F) + band).reshape(-1)).view(3, 2, 2 * J, M, W1, C)
    # note centre and orientation at every band frame, per candidate (they follow the head)
    trm = _view_tracks(tr, M)
    tt = t.unsqueeze(-1)  # (J, M, W1, 1)
    centre = positions(trm, tt, hd[2], dim=0)  # (3, J, M, W1, C)
    yaw, pitch = look_angles(trm, tt, centre, hd, dim=0)  # (J, M, W1, C)
    cth, sth = torch.cos(tr.roll).view(1, M, 1, 1), torch.sin(tr.roll).view(1, M, 1, 1)
    mt = note_frame_matrix((cth, sth), yaw, pitch, transposed=True, leading=True)  # (3, 3, J, M, W1, C)
    return {"t": t, "jj": jj, "g": g, "hh": g[:, 0], "bb": g[:, 1], "centre": centre, "mt": mt, "roll": (cth, sth)}


def _box_hits(b: dict, dot, ok, sk, cfg) -> dict:
    """Both sabers' box tests in one compacted pass (the big box only on the right saber's rows): hits and entry
    parameters (J, M, W, C) of the right saber in the good box (``g``) and the small box (``s``), and of the wrong
    saber in the small box (``w``)."""
    J, M = b["t"].shape[:2]
    dev = b["g"].device
    # boxes in the note frame, components first: (3, M) good-cut boxes, (3, 1) the small cube
    k = _box_constants(cfg, dev)
    lo_g = torch.where(dot.view(1, M), k["dot_lo"], k["good_lo"])  # (3, M)
    hi_g = torch.where(dot.view(1, M), k["dot_hi"], k["good_hi"])
    # prefilter spheres around each box (rows: right saber, then wrong saber): the big box's centre
    # and corner radius (right saber only), the small cube's
    big_r = torch.where(dot, k["dot_r"], k["good_r"]).view(1, M)
    rows_right = (torch.arange(2 * J, device=dev) < J).view(2 * J, 1)
    small_r = big_r.new_full((1, M), k["small_r"])
    if k["nested"]:
        spheres = [(torch.where(rows_right, k["big_c"], 0.0).expand(2 * J, M), torch.where(rows_right, big_r, small_r))]
    else:
        spheres = [(big_r.new_full((1, M), k["big_c"]), torch.where(rows_right, big_r, -1.0)), (None, small_r)]
    (hit_gg, s_gg), (hit_ss, s_ss) = _sparse_hits(
        b["g"],
        b["centre"],
        b["mt"],
        ok,
        sk,
        cfg,
        spheres,
        [(lo_g, hi_g, rows_right), (k["small_lo"], k["small_hi"], None)],
    )
    return {"g": (hit_gg[:J], s_gg[:J]), "s": (hit_ss[:J], s_ss[:J]), "w": (hit_ss[J:], s_ss[J:])}


def _tip_direction(b: dict, dot, sk, cfg):
    """The right saber's tip motion per sweep → its deviation from the arrow (J, M, W, C) degrees (0 for dots, 90
    along the note's depth under the z rule) and its speed (J, M, W, C) m/s."""
    J, M = b["t"].shape[:2]
    hh, bb, centre, mt, t = b["hh"], b["bb"], b["centre"], b["mt"], b["t"]
    cth, sth = b["roll"]
    tip_r = hh[:, :J] + sk[-1] * bb[:, :J]  # (3, J, M, W1, C)
    tip_step = tip_r[:, :, :, 1:] - tip_r[:, :, :, :-1]  # (3, J, M, W, C) world
    z_rule = math.isfinite(cfg.z_dominance)
    if cfg.direction_frame == "full":
        mtd = mt[:, :, :, :, :-1] if cfg.note_motion == "start" else mt[:, :, :, :, 1:]
        lx, ly, *lz = vec.to_local(tip_step, mtd[:, : 3 if z_rule else 2])
    else:  # rolled frame, no look-at
        rel = tip_r - centre
        dr = rel[:, :, :, 1:] - rel[:, :, :, :-1]
        lx, ly, lz = cth * dr[0] + sth * dr[1], -sth * dr[0] + cth * dr[1], [dr[2]]
    nxy = (lx * lx + ly * ly).sqrt().clamp(min=1e-9)
    dev_deg = torch.acos((-ly / nxy).clamp(-1.0, 1.0)) * (180.0 / math.pi)
    if z_rule:
        # the game's GetBasicCutInfo: a tip moving along the note's depth (|z| > 10·|x| and > 10·|y|) has
        # no cut direction and is reported 90° off
        az = lz[0].abs()
        along_z = (az > cfg.z_dominance * lx.abs()) & (az > cfg.z_dominance * ly.abs())
        dev_deg = torch.where(along_z, torch.full_like(dev_deg, 90.0), dev_deg)
    dev_deg = torch.where(dot.view(1, M, 1, 1), torch.zeros_like(dev_deg), dev_deg)  # dots: any direction
    dt = (t[..., 1:] - t[..., :-1]).clamp(min=1e-4).float().unsqueeze(-1)  # (J, M, W, 1)
    return dev_deg, vec.norm(tip_step) / dt  # (J, M, W, C)


def _first_contacts(tr, colour, dot, idx, b, hits, dev_deg, tip_speed, cfg, cut_points) -> Contacts:
    """The first contact per note and candidate (the right saber's, gated by direction and speed, against the
    wrong saber's), its frame, saber, verdict inputs and (``cut_points``) the points the ratings read."""
    J, M, W1 = idx.shape
    W, C = W1 - 1, b["g"].shape[-1]
    dev, jj, hh, bb, centre = b["g"].device, b["jj"], b["hh"], b["bb"], b["centre"]
    (hit_g, s_g), (hit_s, s_s), (hit_w, s_w) = hits["g"], hits["s"], hits["w"]
    along = dev_deg < cfg.direction_tolerance
    if cfg.gate_speed:
        along = along & (tip_speed > cfg.min_speed)

    if cfg.gate_good_box:
        # the big box only takes good cuts (right saber, direction and speed: GameNoteController's
        # HandleBigWasCutBySaber passes allowBadCut = false); anything else must reach the small box
        hit_r = (hit_g & along) | hit_s
        s_r = torch.where(hit_g & along, s_g, s_s)
    else:
        hit_r, s_r = hit_g | hit_s, torch.minimum(s_g, s_s)
    wr, sr = _first(hit_r, s_r, 2)  # (J, M, C)
    ww, sw = _first(hit_w, s_w, 2)
    right = (wr < _NONE) & ((wr.double() + sr.double()) <= (ww.double() + sw.double()))
    cut = (wr < _NONE) | (ww < _NONE)
    w = torch.where(right, wr, ww).clamp(max=W - 1)  # sweep index (J, M, C)
    s_contact = torch.where(right, sr, sw)
    colour_m = colour.long().view(1, M, 1)
    saber = torch.where(right, colour_m, 1 - colour_m)

    def jcm(x):  # (J, M, C, ...) → (J, C, M, ...)
        return x.transpose(1, 2)

    frame = torch.gather(idx, 2, w + 1)  # (J, M, C)
    # flat columns of (J, M, W1, C) at sweep w's two frames, of the contact's saber group in (2J, ...)
    cols = ((jj * M + torch.arange(M, device=dev).view(1, M, 1)) * W1 + w) * C + torch.arange(C, device=dev)
    group = (~right).long() * (J * M * W1 * C)

    def at(x, col):  # (3, ..., W1, C) at flat columns (J, M, C) → (J, M, C, 3)
        return _take(x, col.reshape(-1)).view(3, J, M, C).movedim(0, -1)

    cb = at(centre, cols + C)
    # the verdict reads the note's-colour saber's tip at the contact sweep: |Δtip| / Δt and the arrow deviation
    wg = w.unsqueeze(2)
    speed = torch.gather(tip_speed, 2, wg).squeeze(2)  # (J, M, C)
    dir_dev = torch.where(right, torch.gather(dev_deg, 2, wg).squeeze(2), 180.0)
    points = None
    if cut_points:
        sweep = (at(hh, group + cols), at(hh, group + cols + C), at(bb, group + cols), at(bb, group + cols + C))
        points = CutPoints(*[jcm(x) for x in _cut_points(tr, dot, sweep, (at(centre, cols), cb), s_contact)])
    return Contacts(jcm(cut), jcm(right & cut), jcm(frame), jcm(saber), jcm(dir_dev), jcm(speed), jcm(cb), points)


def _cut_points(tr: Tracks, dot: torch.Tensor, sweep, centres, s_contact: torch.Tensor):
    """Where each contact's cut is: α in the sweep, the blade there and the note's distance to its cut plane,
    (J, M, C) and (J, M, C, 3).

    ``sweep``: the contact saber's hilt at both frames of its sweep and its hilt→tip at both, (J, M, C, 3)
    world; ``centres``: the note centre at both frames; ``s_contact``: where in the sweep the blade first
    touched (α when the tip does not cross the cut plane in that sweep)."""
    ha, hb, ba, bb = sweep
    ca, cb = centres
    M = dot.shape[0]
    ta, tb = ha + ba, hb + bb
    move = tb - ta
    # where the tip crosses the note's cut plane (normal: the arrow; dots: the tip's motion) → α
    arrow = torch.stack([torch.sin(tr.roll), -torch.cos(tr.roll), torch.zeros_like(tr.roll)], -1).view(1, M, 1, 3)
    mhat = move / move.norm(dim=-1, keepdim=True).clamp(min=1e-9)
    normal = torch.where(dot.view(1, M, 1, 1), mhat, arrow.expand_as(mhat))
    da = ((ta - ca) * normal).sum(-1)
    db = ((tb - cb) * normal).sum(-1)
    denom = da - db
    frac = da / torch.where(denom.abs() > 1e-9, denom, torch.full_like(denom, 1e-9))
    crossing = (da <= 0) & (db > 0)
    alpha = torch.where(crossing, frac.clamp(0.0, 1.0), s_contact.clamp(0.0, 1.0))
    al = alpha.unsqueeze(-1)
    cut_hilt = ha + al * (hb - ha)
    cut_tip = ta + al * (tb - ta)
    c_cut = ca + al * (cb - ca)
    pn = torch.cross(cut_tip - cut_hilt, move, dim=-1)
    pn = pn / pn.norm(dim=-1, keepdim=True).clamp(min=1e-9)
    distance = ((c_cut - cut_hilt) * pn).sum(-1).abs()
    return alpha, cut_hilt, cut_tip, distance


def _take(x: torch.Tensor, columns: torch.Tensor) -> torch.Tensor:
    """A components-first array (n, ...) at flat indices ``columns`` (P,) into its trailing axes: (n, P)."""
    return x.reshape(x.shape[0], -1).index_select(1, columns)


def _sparse_hits(blades, centre, mt, ok, sk, cfg, spheres, boxes):
    """Sweep tests of one saber per (R, M, W, C) against ``boxes``, only where some prefilter sphere
    (a box's centre and corner radius) comes within its radius of the bounds of the blade's volume
    between the two frames — elsewhere no blade point can touch the boxes. The compacted work is then
    a flat list of (row, note, sweep, candidate).

    Components first: ``blades`` (3, 2, R, M, W1, C) hilt and hilt→tip, R = G·J rows (G sabers' groups
    of the J rows); ``centre`` (3, J, M, W1, C), ``mt`` (3, 3, J, M, W1, C) world→note (v @ mt) and ``ok``
    (J, M, W, 1) are shared by the groups; ``spheres``: [(centre offset (R or 1, M) along the note's z
    axis or None, radius (R or 1, M); negative: off)], a pair is tested when it is near any of them;
    ``boxes``: [(lo, hi, on)] bounds (3, M) per note or (3, 1), and the rows (R, 1) bool it is tested on
    (None: all; a box's result elsewhere is meaningless).
    Returns [(hit (R, M, W, C) bool, s (R, M, W, C) float entry parameter, 1 where no hit)] per box.

    The steps: the blade volume's bounds (:func:`_sweep_bounds`), the spheres' prefilter (:func:`_near_spheres`),
    the kept pairs' blades in their note's frame (:func:`_note_frame_blades`), the game's second cull
    (:func:`_game_cull`), the segments (:func:`_sweep_segments`) and their box tests.
    """
    R, M, W1, C = blades.shape[2:]
    W = W1 - 1
    c1 = centre[:, :, :, :-1] if cfg.note_motion == "start" else centre[:, :, :, 1:]  # where the note is tested
    game = cfg.swept == "game" and cfg.sweep
    lo, hi, wid = _sweep_bounds(blades[:, 0], blades[:, 1], sk, game)
    active = _near_spheres(c1, centre, mt, lo, hi, spheres, cfg, R) & ok
    active = active.reshape(R, M, W, C)
    # flat indices: lin into (R, M, W, C) (sweep w, ends at frame w + 1); into (R, M, W1, C) for frames
    lin = active.reshape(-1).nonzero().squeeze(1)
    out = [
        (
            torch.zeros(R * M * W * C, dtype=torch.bool, device=blades.device),
            torch.ones(R * M * W * C, dtype=blades.dtype, device=blades.device),
        )
        for _ in boxes
    ]
    if lin.numel() == 0:
        return [(h.view(R, M, W, C), s_.view(R, M, W, C)) for h, s_ in out]
    f = _note_frame_blades(blades, centre, mt, lin, wid, boxes, cfg, game)
    if game:
        kept = _game_cull(f, sk, boxes, M)
        if kept is None:
            return [(h.view(R, M, W, C), s_.view(R, M, W, C)) for h, s_ in out]
        f = kept
    p0, p1 = _sweep_segments(f, blades, centre, mt, sk, cfg, game)
    res = segment_boxes(p0, p1, [(lo_m.unsqueeze(1), hi_m.unsqueeze(1)) for lo_m, hi_m in f["bounds"]], dim=0)
    for (hit_d, s_d), (_, s) in zip(out, res):
        first = s.amin(0)  # entry of the first hit, _BIG if none
        any_ = first <= 1.0
        hit_d[f["lin"]] = any_
        s_d[f["lin"]] = torch.where(any_, first, torch.ones_like(first))
    return [(h.view(R, M, W, C), s_.view(R, M, W, C)) for h, s_ in out]


def _sweep_bounds(hh, bb, sk, game: bool):
    """Axis-aligned bounds lo, hi (3, R, M, W, C) of the blade's volume over each sweep, and (game) the
    widening (3, R, M, W, C) of the game's blade box, else None."""
    # the sweep stays inside the axis-aligned bounds of the blade at both frames (keypoints are
    # convex combinations of hilt and tip): skip notes farther than ``reach`` from those bounds
    aa = hh + sk[0] * bb  # first and last keypoints
    tt = hh + sk[-1] * bb
    if game:
        # ThreePointsToBox(top, bottom, previous mid): the blade now, widened perpendicular to itself
        # by the distance to the previous blade's midpoint (zero thickness)
        rel = hh[:, :, :, :-1] + 0.5 * bb[:, :, :, :-1] - hh[:, :, :, 1:]
        b_now = bb[:, :, :, 1:]
        dn = b_now / vec.norm(b_now).clamp(min=1e-9)
        wid = rel - vec.dot(rel, dn) * dn  # (3, R, M, W, C)
        a1, t1 = aa[:, :, :, 1:], tt[:, :, :, 1:]
        lo = torch.minimum(torch.minimum(a1, a1 + wid), torch.minimum(t1, t1 + wid))
        hi = torch.maximum(torch.maximum(a1, a1 + wid), torch.maximum(t1, t1 + wid))
        return lo, hi, wid
    a0, a1, t0, t1 = aa[:, :, :, :-1], aa[:, :, :, 1:], tt[:, :, :, :-1], tt[:, :, :, 1:]
    lo = torch.minimum(torch.minimum(a0, a1), torch.minimum(t0, t1))
    hi = torch.maximum(torch.maximum(a0, a1), torch.maximum(t0, t1))
    return lo, hi, None


def _near_spheres(c1, centre, mt, lo, hi, spheres, cfg, R: int):
    """Pairs (G, Js, M, W, C) bool where some prefilter sphere about the tested note comes within its radius of the
    sweep's bounds."""
    _, _, M, W, C = lo.shape
    Js = centre.shape[1]
    G = R // Js
    moved = vec.norm(c1 - centre[:, :, :, :-1]) if cfg.note_motion == "relative" else 0.0
    lo6, hi6 = lo.view(3, G, Js, M, W, C), hi.view(3, G, Js, M, W, C)
    active = None
    for off, rad in spheres:
        # mt's columns are the note axes in world coordinates: the offset runs along column z
        sc = c1.unsqueeze(1)
        if off is not None:
            sc = sc + off.view(-1, Js if off.shape[0] == R else 1, M, 1, 1) * mt[:, 2, :, :, 1:].unsqueeze(1)
        r = rad.view(-1, Js if rad.shape[0] == R else 1, M, 1, 1) + moved
        inside = (sc >= lo6 - r) & (sc <= hi6 + r)  # (3, G, Js, M, W, C)
        near = inside[0] & inside[1] & inside[2]
        active = near if active is None else active | near
    return active


def _note_frame_blades(blades, centre, mt, lin, wid, boxes, cfg, game: bool) -> dict:
    """For the kept pairs ``lin``: frame indices, the note's frame and centre at the test, the hilt ``h1``, blade
    ``b1`` and (game) widening ``wl`` (3, P) in that frame, and each box's bounds per pair (or shared)."""
    R, M, W1, C = blades.shape[2:]
    W, Js = W1 - 1, centre.shape[1]
    jm = torch.div(lin, W * C, rounding_mode="floor")  # (row, note) index into (R, M)
    l0 = lin + jm * C  # frame w in (R, M, W1, C)
    l1 = l0 + C  # frame w + 1
    shared = Js * M * W1 * C  # centre / mt columns: group-free
    l0s, l1s = torch.remainder(l0, shared), torch.remainder(l1, shared)
    mv = torch.remainder(jm, M)
    ln = l0s if cfg.note_motion == "start" else l1s  # the note's frame of the test
    m1 = _take(mt.reshape(9, *mt.shape[2:]), ln).view(3, 3, -1)  # (3, 3, P)
    cc1 = _take(centre, ln)
    hb1 = blades.reshape(3, 2, -1).index_select(2, l1)  # (3, hilt | blade, P)
    # keypoints in the note frame: (hilt − centre)·M + s·(blade·M) — (3, P) products, not (3, K, P);
    # hilt, blade and (game) widening turned in one pass
    vs = [hb1[:, 0] - cc1, hb1[:, 1]] + ([_take(wid, lin)] if game else [])
    loc = (torch.stack(vs, 1).unsqueeze(1) * m1.unsqueeze(2)).sum(0)  # (3, 2 or 3, P)
    bounds = [
        (
            lo_b if lo_b.shape[1] == 1 else lo_b.index_select(1, mv),
            hi_b if hi_b.shape[1] == 1 else hi_b.index_select(1, mv),
        )
        for lo_b, hi_b, _ in boxes
    ]
    return {
        "lin": lin,
        "jm": jm,
        "l0": l0,
        "l0s": l0s,
        "m1": m1,
        "cc1": cc1,
        "h1": loc[:, 0],
        "b1": loc[:, 1],
        "wl": loc[:, 2] if game else None,
        "bounds": bounds,
    }


def _game_cull(f: dict, sk, boxes, M: int) -> dict | None:
    """The game's exact second cull in the note frame: every tested segment lies in the game's rectangle, whose
    corners are the blade's ends now and those ends widened; pairs whose rectangle bounds miss every box in use on
    their row (by more than a margin far above float rounding) cannot hit. ``f`` with only the kept pairs (None
    when none is left); the frame fields only the game's segments read (h1, b1, wl, bounds, lin) are narrowed."""
    h1, b1, wl = f["h1"], f["b1"], f["wl"]  # (3, P) widening, note frame
    e0, e1 = h1 + sk[0] * b1, h1 + sk[-1] * b1
    rlo = torch.minimum(e0, e1) + wl.clamp(max=0.0)  # (3, P)
    rhi = torch.maximum(e0, e1) + wl.clamp(min=0.0)
    keep = None
    row = torch.div(f["jm"], M, rounding_mode="floor")
    for (lo_m, hi_m), (_, _, on) in zip(f["bounds"], boxes):
        overlap = (rlo <= hi_m + _CULL_MARGIN) & (rhi >= lo_m - _CULL_MARGIN)
        near = overlap[0] & overlap[1] & overlap[2]
        if on is not None:
            near = near & on.reshape(-1).index_select(0, row)
        keep = near if keep is None else keep | near
    sub = keep.nonzero().squeeze(1)
    if sub.numel() == 0:
        return None
    bounds = [
        (
            lo_m if lo_m.shape[1] == 1 else lo_m.index_select(1, sub),
            hi_m if hi_m.shape[1] == 1 else hi_m.index_select(1, sub),
        )
        for lo_m, hi_m in f["bounds"]
    ]
    return {
        **f,
        "lin": f["lin"].index_select(0, sub),
        "h1": h1.index_select(1, sub),
        "b1": b1.index_select(1, sub),
        "wl": wl.index_select(1, sub),
        "bounds": bounds,
    }


def _sweep_segments(f: dict, blades, centre, mt, sk, cfg, game: bool):
    """The segments p0 → p1 (3, K+1 or K+2, P) tested against the boxes in each pair's note frame: K keypoints'
    sweeps (or, game, segments across its rectangle) and the blade at the later frame (+ game: the far edge)."""
    skv = sk.view(1, -1, 1)
    loc1 = f["h1"].unsqueeze(1) + skv * f["b1"].unsqueeze(1)  # (3, K, P)
    if not cfg.sweep:  # ablation: the blade at each frame only, no sweep between
        start = loc1
    elif game:  # segments across the game's rectangle, from its far edge
        start = loc1 + f["wl"].unsqueeze(1)
    else:
        hb0 = blades.reshape(3, 2, -1).index_select(2, f["l0"])
        kp0 = hb0[:, 0].unsqueeze(1) + skv * hb0[:, 1].unsqueeze(1)
        if cfg.note_motion == "relative":  # the note moves along with the sweep
            m0 = _take(mt.reshape(9, *mt.shape[2:]), f["l0s"]).view(3, 3, 1, -1)
            start = vec.to_local(kp0 - _take(centre, f["l0s"]).unsqueeze(1), m0)
        else:  # the note stands where it is at the later frame
            start = vec.to_local(kp0 - f["cc1"].unsqueeze(1), f["m1"].unsqueeze(2))
    if game:  # K segments across + blade at the later frame + far edge
        p0 = torch.cat([start, loc1[:, :1], start[:, :1]], dim=1)
        p1 = torch.cat([loc1, loc1[:, -1:], start[:, -1:]], dim=1)
    else:  # K sweeps + blade at the later frame
        p0 = torch.cat([start, loc1[:, :1]], dim=1)
        p1 = torch.cat([loc1, loc1[:, -1:]], dim=1)  # (3, K+1, P)
    return p0, p1


def _view_tracks(tr: Tracks, M: int) -> Tracks:
    """``tr``'s fields as (1, M, 1, 1) against (J, M, W1, C) band arrays; a scene of several heights' per-row
    fields as (J, M, 1, 1)."""
    return Tracks(
        tr.time.view(1, M, 1, 1),
        tr.x.view(1, M, 1, 1),
        tr.y_end.view(-1, M, 1, 1),
        tr.gravity.view(-1, M, 1, 1),
        tr.roll.view(1, M, 1, 1),
        tr.njs,
        tr.hjd,
    )


def bomb_contacts(
    tr: Tracks, hilt: torch.Tensor, tip: torch.Tensor, head: torch.Tensor, times: torch.Tensor, cfg: CutConfig
) -> tuple[torch.Tensor, torch.Tensor]:
    """Whether each bomb (J, C, B) is touched by either blade in its band, and the frame of first touch."""
    J, C, F = hilt.shape[:3]
    B = len(tr)
    dev = hilt.device
    if B == 0:
        return torch.zeros(J, C, 0, dtype=torch.bool, device=dev), torch.zeros(J, C, 0, dtype=torch.long, device=dev)
    idx_all, valid_all = frame_band(tr.time, times, cfg.reach / tr.njs, cfg.after)
    W1 = idx_all.shape[-1]
    K = max(int(cfg.keypoints), 2)
    step = max(1, int(cfg.chunk_elements // max(W1 * C * 2 * (K + 1) * 3, 1)))
    sk = torch.linspace(cfg.blade_start, cfg.blade_end, K, device=dev)
    hits, frames = [], []
    jj = torch.arange(J, device=dev).view(J, 1, 1)
    for m0 in range(0, B, step):
        sl = slice(m0, min(B, m0 + step))
        idx, valid = idx_all[:, sl], valid_all[:, sl]
        M = idx.shape[1]
        sub = tr.take(torch.arange(sl.start, sl.stop, device=dev))
        t = times[jj, idx]
        hz = _gather_frames(head[..., 2], idx)
        h = _gather_frames(hilt, idx)
        b = _gather_frames(tip, idx) - h
        trm = _view_tracks(sub, M)
        centre = positions(trm, t.unsqueeze(-1), hz)
        rel = h.unsqueeze(-2) + sk.view(-1, 1) * b.unsqueeze(-2) - centre.view(J, M, W1, C, 1, 1, 3)
        p0 = torch.cat([rel[:, :, :-1], rel[:, :, 1:, ..., :1, :]], dim=-2)
        p1 = torch.cat([rel[:, :, 1:], rel[:, :, 1:, ..., -1:, :]], dim=-2)
        hit = segment_sphere(p0, p1, cfg.bomb_radius).any(-1).any(-1)  # (J, M, W, C)
        hit = hit & (valid[..., :-1] & valid[..., 1:]).unsqueeze(-1)
        w, _ = _first(hit, hit.float(), 2)  # (J, M, C)
        frame = torch.gather(idx.unsqueeze(-1).expand(J, M, W1, C), 2, (w.clamp(max=W1 - 2) + 1).unsqueeze(2)).squeeze(
            2
        )
        hits.append((w < _NONE).transpose(1, 2))
        frames.append(frame.transpose(1, 2))
    return torch.cat(hits, 2), torch.cat(frames, 2)


__all__ = [
    "CutConfig",
    "Contacts",
    "CutPoints",
    "good_cuts",
    "note_contacts",
    "bomb_contacts",
    "frame_band",
    "game_rules",
]
