"""Why each note got its TorchSaber verdict: one row per note, from the quantities the simulator computes.

:func:`explain` runs the one judgement step (:func:`generator.torchsaber.step.judge`, as ``simulate`` does)
on a recording and lays out, per colour note, what decided the verdict: which saber touched which box
first, the tip's angle to the arrow and its speed against the thresholds that applied, the before/after
ratings and accuracy points of good cuts — and, from the replay's own note events, the game's verdict
and whether the two agree. It is a diagnostic (``psp simulate --explain``): it changes no rule.

Two quantities are not kept by the simulator and are computed here with its own helpers
(:mod:`~generator.torchsaber.placement`, :func:`~generator.torchsaber.cuts.note_contacts`):

* the closest blade approach: over the note's contact band (``cuts.frame_band``), the least distance
  from the note centre (``placement.positions``) to either blade's cutting part (``blade_start`` to
  ``blade_end``), and for notes the note's-colour saber did not cut, that saber's tip angle to the arrow
  and speed at its own closest frame (the formula of ``cuts``: tip step in the note frame);
* which box took the cut: the contacts say only whether the note's-colour saber cut first; a second
  ``note_contacts`` pass with a vanishing bad-cut cube finds the first good-cut-box contact, and the cut
  went through the good-cut box when that is the same sweep.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pandas as pd
import torch

from generator.beatmap.types import Beatmap
from generator.replay import resample
from generator.replay.types import Recording
from generator.torchsaber import scoring
from generator.torchsaber.collide import point_box_distance
from generator.torchsaber.cuts import CutConfig, frame_band, note_contacts
from generator.torchsaber.events import recorded_outcomes
from generator.torchsaber.placement import Tracks, look_angles, positions, to_note_frame
from generator.torchsaber.saber import saber_blades
from generator.torchsaber.scene import Scene, default_device, prepare_scene
from generator.torchsaber.simulate import _time_in_sweep, mirror_poses
from generator.torchsaber.step import SimConfig, judge
from generator.torchsaber.types import OUTCOME_BAD, OUTCOME_GOOD, OUTCOME_MISS, OUTCOME_NAMES

DIRECTION_NAMES = ("up", "down", "left", "right", "up-left", "up-right", "down-left", "down-right", "any")
COLOUR_NAMES = ("red", "blue")  # colour 0 is cut by the left saber, 1 by the right one
SABER_NAMES = ("left", "right")
_NO_BOX = 1e-6  # m: the bad-cut cube of the box probe (nothing reaches it)


def explain(beatmap: Beatmap, recording: Recording, *, device=None, config: SimConfig | None = None) -> pd.DataFrame:
    """One row per colour note (map order) saying why TorchSaber judged it as it did.

    Columns: index, time, color, lane, layer, direction, kind; ``verdict`` (good / bad / miss, the same as
    ``simulate(...).outcome``), ``recorded`` (the game's verdict from the BSOR note events, "" when the
    replay has none for the note), ``agree`` (same verdict; NA when not recorded) and ``good_agree``
    (both good or both not: :func:`events.agreement`'s good-cut agreement is its mean); ``saber`` and
    ``box`` of the first contact ("good-cut", "bad-cut" or "none"); ``cut_time``; ``angle`` (degrees of
    the note's-colour tip motion off the arrow, at the cut when that saber cut, else at its closest
    approach: ``angle_at``), ``tolerance`` (degrees; NaN for dots, which take any direction), ``speed`` and
    ``min_speed`` (m/s); ``closest`` (m, blade to note centre), ``closest_saber``, ``closest_time``,
    ``box_gap`` (m, the note's-colour saber to its good-cut box, 0 when it entered; see
    :func:`closest_approach`); ``pre``, ``post``, ``acc`` (accuracy points) and ``points`` of good cuts;
    ``reason`` (one sentence, never empty)."""
    cfg = config or SimConfig()
    scene, poses, times = _prepare(beatmap, recording, cfg, device)
    hs, ts, hd = saber_blades(poses)
    v = judge(scene, poses, times, cfg, cut_points=True)
    c = v.contacts
    outcome = torch.where(~c.cut, OUTCOME_MISS, torch.where(v.good, OUTCOME_GOOD, OUTCOME_BAD))[0, 0]
    near = closest_approach(scene, hs, ts, hd, times, cfg.cut)
    df = _frame(
        beatmap, scene, cfg.cut, _host(outcome), c, v, times, near, _good_box(scene, c, hs, ts, hd, times, cfg.cut)
    )
    _add_recorded(df, beatmap, recording)
    df["reason"] = [_reason(r) for r in df.itertuples(index=False)]
    return df


def disagreements(df: pd.DataFrame) -> pd.DataFrame:
    """The rows of an :func:`explain` table where TorchSaber's verdict differs from the game's."""
    return df[df["agree"].eq(False).fillna(False).astype(bool)]


def _prepare(beatmap: Beatmap, recording: Recording, cfg: SimConfig, device):
    """Scene, poses (1, 1, F, 3, 7) and times (1, F) exactly as ``simulate`` builds them (resampling,
    recorded jump distance and height, left-handed mirroring)."""
    rec = recording
    if cfg.rate:
        rec = resample(rec, float(cfg.rate))
    jd = (rec.metadata or {}).get("jump_distance")
    try:
        jd = float(jd) if jd is not None else None
    except (TypeError, ValueError):
        jd = None
    height = float(rec.height) if rec.height is not None and math.isfinite(rec.height) else float("nan")
    dev = torch.device(device) if device is not None else default_device()
    p = torch.as_tensor(np.asarray(rec.poses, dtype=np.float32))
    if rec.left_handed:
        p = mirror_poses(p)
    scene = prepare_scene(beatmap, height, jd, dev)
    t = torch.as_tensor(np.asarray(rec.times, dtype=np.float64), device=dev)
    return scene, p.to(dev).view(1, 1, *p.shape), t.view(1, -1)


def closest_approach(scene: Scene, hilt, tip, head, times, cfg: CutConfig, substeps: int = 16) -> dict[str, np.ndarray]:
    """Closest approach of the blades to each note over its contact band (not kept by the simulator).

    ``hilt``/``tip`` (3, 2, 1, 1, F), ``head`` (3, 1, 1, F) from ``saber_blades``; ``times`` (1, F). Each
    sweep between two frames is sampled at ``substeps`` blades (hilt and tip moved linearly), against
    the note where it stands at the later frame (``note_motion="end"``). Returns (N,) arrays:
    ``distance`` (m, note centre to the nearer blade's cutting part, ``blade_start``…``blade_end``),
    ``saber``, ``time``; for the note's-colour saber, ``box_gap`` (m from its good-cut box, 0 inside)
    and, at the sweep that comes nearest that box, ``angle`` (degrees off the arrow, 0 for dots) and
    ``speed`` (m/s of the tip), with the formulas of ``cuts``."""
    tr = scene.notes
    N = len(tr)
    if N == 0:
        return {
            k: np.zeros(0, np.int64 if k == "saber" else np.float64)
            for k in ("distance", "saber", "time", "box_gap", "angle", "speed")
        }
    idx, valid = frame_band(tr.time, times, cfg.reach / tr.njs, cfg.after)
    idx, valid = idx[0], valid[0]  # (N, W1)
    t = times[0][idx]
    hilt, tip, head = hilt[:, :, 0, 0][..., idx], tip[:, :, 0, 0][..., idx], head[:, 0, 0][..., idx]
    trv = Tracks(*(getattr(tr, f).view(N, 1) for f in ("time", "x", "y_end", "gravity", "roll")), tr.njs, tr.hjd)
    centre = positions(trv, t, head[2], dim=0)  # (3, N, W1)
    a, b = hilt + cfg.blade_start * (tip - hilt), hilt + cfg.blade_end * (tip - hilt)  # (3, 2, N, W1)
    u = torch.linspace(0.0, 1.0, substeps, device=a.device)
    a_s, b_s = _sweep(a, u), _sweep(b, u)  # (3, 2, N, W, S)
    ok = (valid[:, :-1] & valid[:, 1:]).view(1, N, -1, 1)
    c1 = centre[:, :, 1:].view(3, 1, N, -1, 1)
    dist = _segment_distance(c1, a_s, b_s).masked_fill(~ok, float("inf")).flatten(2)  # (2, N, W·S)
    d_sab, k_sab = dist.min(2)
    sab = d_sab.argmin(0)
    rows = torch.arange(N, device=idx.device)
    k = k_sab[sab, rows]
    w, s = k // substeps, u[k % substeps]
    when = t[rows, w] + s.double() * (t[rows, w + 1] - t[rows, w])
    col = scene.colour.long()
    gap, w_own = _box_gap(trv, t, centre, head, a_s[:, col, rows], b_s[:, col, rows], ok, scene.dot, cfg)
    angle, speed = _tip_direction(trv, t, centre, head, b[:, col, rows], w_own + 1, scene.dot, cfg)
    return {
        "distance": _host(d_sab[sab, rows]),
        "saber": _host(sab),
        "time": _host(when),
        "box_gap": _host(gap),
        "angle": _host(angle),
        "speed": _host(speed),
    }


def _sweep(x, u):
    """Points (3, ..., W1) at the fractions ``u`` (S,) of each sweep between frames: (3, ..., W, S)."""
    x0, x1 = x[..., :-1].unsqueeze(-1), x[..., 1:].unsqueeze(-1)
    return x0 + u * (x1 - x0)


def _box_gap(trv, t, centre, head, a, b, ok, dot, cfg: CutConfig, points: int = 9):
    """Least distance (N,) of the blade samples ``a``→``b`` (3, N, W, S) from each note's good-cut box
    (dots: the dot box) in the note frame at the sweep's later frame, and the sweep (N,) where it is."""
    f = torch.linspace(0.0, 1.0, points, device=a.device)
    kp = a.unsqueeze(-1) + f * (b - a).unsqueeze(-1)  # (3, N, W, S, P)
    rel = (kp - centre[:, :, 1:, None, None]).movedim(0, -1)  # (N, W, S, P, 3)
    roll = (torch.cos(trv.roll).view(-1, 1, 1, 1), torch.sin(trv.roll).view(-1, 1, 1, 1))
    if cfg.direction_frame == "full":
        yaw, pitch = look_angles(trv, t, centre, head, dim=0)  # (N, W1)
        local = to_note_frame(rel, roll, yaw[:, 1:, None, None], pitch[:, 1:, None, None])
    else:
        local = to_note_frame(rel, roll)
    size = torch.where(
        dot.view(-1, 1), torch.tensor(cfg.dot_box, device=a.device), torch.tensor(cfg.good_box, device=a.device)
    ).view(-1, 1, 1, 1, 3)
    mid = torch.tensor([0.0, 0.0, cfg.good_box_z], device=a.device)
    gap = point_box_distance(local, mid - size / 2, mid + size / 2).amin((2, 3))  # (N, W)
    gap = gap.masked_fill(~ok[0, :, :, 0], float("inf"))
    return gap.min(1)


def _segment_distance(p, a, b):
    """Distance (...) from points ``p`` to segments a→b, all components first (3, ...)."""
    d = b - a
    s = (((p - a) * d).sum(0) / (d * d).sum(0).clamp(min=1e-12)).clamp(0.0, 1.0)
    return (a + s * d - p).norm(dim=0)


def _tip_direction(trv, t, centre, head, tip, w, dot, cfg: CutConfig):
    """Tip angle off the arrow (degrees) and speed (m/s) over the sweep ending at band frame ``w`` (N,),
    measured as ``cuts`` does: the tip step turned into the note frame at the later frame."""
    rows = torch.arange(len(w), device=w.device)
    step = (tip[:, rows, w] - tip[:, rows, w - 1]).T  # (N, 3) world
    dt = (t[rows, w] - t[rows, w - 1]).clamp(min=1e-4).float()
    roll = (torch.cos(trv.roll[:, 0]), torch.sin(trv.roll[:, 0]))
    if cfg.direction_frame == "full":
        yaw, pitch = look_angles(trv, t, centre, head, dim=0)  # (N, W1)
        local = to_note_frame(step, roll, yaw[rows, w], pitch[rows, w])
    else:
        local = to_note_frame(step, roll)
    n = local[:, :2].norm(dim=1).clamp(min=1e-9)
    angle = torch.acos((-local[:, 1] / n).clamp(-1.0, 1.0)) * (180.0 / math.pi)
    return torch.where(dot, torch.zeros_like(angle), angle), step.norm(dim=1) / dt


def _good_box(scene: Scene, c, hilt, tip, head, times, cfg: CutConfig) -> np.ndarray:
    """(N,) bool: the first contact was the note's-colour saber through the good-cut box. Found by a
    second contact pass with a vanishing bad-cut cube: the cut took the good-cut box when that pass's
    first contact is on the same frame (``cuts`` prefers the good-cut box within a sweep)."""
    right = c.right[0, 0]
    out = torch.zeros_like(right)
    sel = right.nonzero().squeeze(1)
    if sel.numel():
        probe = note_contacts(
            scene.notes.take(sel),
            scene.colour[sel],
            scene.dot[sel],
            hilt,
            tip,
            head,
            times,
            replace(cfg, bad_box=_NO_BOX),
            components_first=True,
        )
        out[sel] = probe.right[0, 0] & (probe.frame[0, 0] == c.frame[0, 0, sel])
    return _host(out)


def _frame(beatmap, scene, cfg: CutConfig, outcome, c, v, times, near, good_box) -> pd.DataFrame:
    """The explanation table without the recorded verdicts and the reasons."""
    n = beatmap.notes
    cut, right = _host(c.cut[0, 0]), _host(c.right[0, 0])
    good = outcome == OUTCOME_GOOD
    dist = _host(c.points.distance[0, 0]).astype(np.float64)
    pre, post = _host(v.pre[0, 0]).astype(np.float64), _host(v.post[0, 0]).astype(np.float64)
    acc = _host(scoring.accuracy_points(np.where(good, dist, scoring.ACC_DISTANCE)))
    pts = _host(
        scoring.note_points(
            np.where(good, pre, 0.0), np.where(good, post, 0.0), np.where(good, dist, scoring.ACC_DISTANCE), scene.kind
        )
    )
    dot = _host(scene.dot)
    return pd.DataFrame(
        {
            "index": np.arange(len(n)),
            "time": np.asarray(n.time, np.float64),
            "color": [COLOUR_NAMES[int(x)] if x in (0, 1) else str(int(x)) for x in n.color],
            "lane": np.asarray(n.x, np.int64),
            "layer": np.asarray(n.y, np.int64),
            "direction": [DIRECTION_NAMES[int(d)] if 0 <= d <= 8 else str(int(d)) for d in n.direction],
            "kind": np.asarray(n.kind, np.int64),
            "verdict": [OUTCOME_NAMES[int(o)] for o in outcome],
            "saber": np.where(cut, np.array(SABER_NAMES)[_host(c.saber[0, 0])], ""),
            "box": np.where(~cut, "none", np.where(good_box, "good-cut", "bad-cut")),
            "cut_time": np.where(cut, _host(_time_in_sweep(times, c.frame, c.points.alpha)[0, 0]), np.nan),
            "angle": np.where(right, _host(c.dir_dev[0, 0]), near["angle"]).astype(np.float64),
            "angle_at": np.where(right, "cut", "closest"),
            "tolerance": np.where(dot, np.nan, cfg.direction_tolerance),
            "speed": np.where(right, _host(c.speed[0, 0]), near["speed"]).astype(np.float64),
            "min_speed": np.full(len(n), cfg.min_speed),
            "closest": near["distance"].astype(np.float64),
            "closest_saber": np.array(SABER_NAMES)[near["saber"]],
            "closest_time": near["time"],
            "box_gap": near["box_gap"].astype(np.float64),
            "pre": np.where(good, pre, np.nan),
            "post": np.where(good, post, np.nan),
            "acc": np.where(good, acc, -1),
            "points": np.where(good, pts, 0),
        }
    )


def _add_recorded(df: pd.DataFrame, beatmap: Beatmap, recording: Recording) -> None:
    """Add the game's verdicts (``recorded``) and the agreement columns, in place."""
    if len(recording.events):
        rec, _ = recorded_outcomes(beatmap, recording.events)
    else:
        rec = np.full(len(df), -1, dtype=np.int64)
    has = rec >= 0
    names = np.array(OUTCOME_NAMES)
    df.insert(8, "recorded", np.where(has, names[np.clip(rec, 0, None)], ""))
    ours = df["verdict"].to_numpy()
    df.insert(9, "agree", pd.array(np.where(has, ours == df["recorded"].to_numpy(), False), dtype="boolean"))
    df.insert(10, "good_agree", pd.array((ours == "good") == (df["recorded"].to_numpy() == "good"), dtype="boolean"))
    df.loc[~has, ["agree", "good_agree"]] = pd.NA


def _reason(r) -> str:
    """One sentence: what decided the verdict (and, when it differs, what the game said)."""
    tol = "any direction" if math.isnan(r.tolerance) else f"< {r.tolerance:.0f}°"
    how = f"tip {r.angle:.0f}° off the arrow ({tol}) at {r.speed:.1f} m/s (> {r.min_speed:.1f})"
    if r.verdict == "good":
        why = f"{r.saber} saber through the good-cut box, {how}"
    elif r.verdict == "bad" and r.saber != _own_saber(r.color):
        why = f"the {r.saber} (wrong) saber reached the bad-cut cube first"
    elif r.verdict == "bad":
        fails = []
        if not math.isnan(r.tolerance) and r.angle >= r.tolerance:
            fails.append(f"tip {r.angle:.0f}° off the arrow (≥ {r.tolerance:.0f}°)")
        if r.speed <= r.min_speed:
            fails.append(f"tip {r.speed:.1f} m/s (≤ {r.min_speed:.1f})")
        why = f"{r.saber} saber through the {r.box} box, " + (" and ".join(fails) or how)
    else:
        why = f"no blade touched a box in the note's window; {_near(r)}"
    if r.recorded and r.recorded != r.verdict:
        return f"game: {r.recorded}; TorchSaber: {why}"
    return why


def _near(r) -> str:
    """Where the blades were for a note nobody cut: the colour saber against its good-cut box, and the
    nearest blade to the centre."""
    own = _own_saber(r.color)
    if r.box_gap <= 0.0:
        head = (
            f"the {own} saber entered the good-cut box with its tip {r.angle:.0f}° off the arrow "
            f"(the box takes only swings within {r.tolerance:.0f}°)"
        )
    else:
        head = f"the {own} saber stayed {r.box_gap:.2f} m from the good-cut box"
    return (
        f"{head}; nearest blade {r.closest:.2f} m from the centre ({r.closest_saber} saber at {r.closest_time:.3f} s)"
    )


def _own_saber(color: str) -> str:
    return SABER_NAMES[COLOUR_NAMES.index(color)] if color in COLOUR_NAMES else "?"


def _host(t: torch.Tensor) -> np.ndarray:
    return t.detach().cpu().numpy()


__all__ = ["explain", "disagreements", "closest_approach", "DIRECTION_NAMES", "COLOUR_NAMES", "SABER_NAMES"]
