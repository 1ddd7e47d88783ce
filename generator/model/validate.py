"""Validation of a trained player model on held-out players × held-out maps (plays it never trained on).

For a fixed set of held-out chunks (same items in every condition, so comparisons are paired):

* the VAE's reconstruction error (encode the true chunk, decode its most likely codes with the style of 5
  exemplars);
* chunks sampled from the game encoder: the best of ``n`` candidates, the mean over candidates, and the
  candidates' average as one prediction — for N_ref = 0, 1, 5 exemplars of the player's own other plays and
  for 5 **shuffled** exemplars (another held-out player's);
* two baselines: hold the last keyframe; the training set's mean motion given the history (a ridge
  regression from the two history keyframes to the chunk's change, fitted on training items);
* how well the game encoder predicts the true chunk's codes (NLL of the encoder's most likely code per channel,
  and the JSD between the two distributions) — the training objective, measured on held-out plays;
* Wilcoxon signed-rank tests over items (one-sided) for the comparisons the issue asks for;
* a linear probe from each held-out player's mean style token to the world's latent traits (5-fold
  cross-validated R² per trait). The traits are analysis only: they never reach the model.

Errors are per keyframe, averaged over the three devices and the chunk: position in cm, rotation in degrees
(geodesic), on world poses rebuilt from the features (``keyframes.features_to_world``).
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import torch
from scipy.stats import wilcoxon

from .ccm import PlayerModel, jsd_from_logits
from .config import ModelConfig, TrainConfig
from .keyframes import pose_errors
from .sampler import Items, ItemSampler

RIDGE_ITEMS = 20000
RIDGE_LAMBDA = 1e-3
PROBE_SEGMENTS = 8
PROBE_TRAITS = (
    "skill",
    "timing_sd",
    "spatial_sd",
    "dir_sd",
    "swing_rate",
    "hand_speed",
    "backswing",
    "followthrough",
    "arm_gain",
    "stream_cap",
    "tech_cap",
    "reaction_need",
    "anticipation",
    "sway_amp",
    "sway_freq",
    "posture_y",
    "height",
)


def _errors(pred: np.ndarray, true: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean position (cm) and rotation (deg) error over keyframes and devices: pred (..., T, 27) vs true."""
    pos, rot = pose_errors(pred, true)
    return pos.mean((-1, -2)), rot.mean((-1, -2))


def _eligible_plays(sampler: ItemSampler, need: int) -> np.ndarray:
    """Validation plays whose player has at least ``need`` exemplar plays on other maps."""
    ok = np.array([len(sampler.exemplar_pool(int(p))) >= need for p in sampler.targets])
    if not ok.any():
        raise ValueError(f"no held-out play has {need} exemplar plays of its player")
    return sampler.targets[ok]


def _eligible_items(plays: np.ndarray, sampler: ItemSampler, rng: np.random.Generator, n: int) -> Items:
    """``n`` random items (play, chunk start) of the eligible ``plays``, sorted."""
    play = rng.choice(plays, size=n, replace=True)
    start = (rng.random(n) * sampler.n_starts[play]).astype(np.int64)
    order = np.lexsort((start, play))
    return Items(play[order], start[order])


def _donors(plays: np.ndarray, sampler: ItemSampler, rng: np.random.Generator, items: Items) -> np.ndarray:
    """For each item, one of the eligible ``plays`` of another held-out player (shuffled exemplars)."""
    cache, cands = sampler.cache, plays
    out = np.empty(len(items.play), np.int64)
    for b, p in enumerate(items.play):
        other = cands[cache.player[cands] != cache.player[p]]
        out[b] = rng.choice(other)
    return out


def _ridge(sampler: ItemSampler, rng: np.random.Generator, n: int):
    """Weights of the mean-motion baseline: chunk − last history keyframe ≈ [history, 1] · W."""
    items = sampler.draw_items(rng, n)
    hist, target = sampler.motion(items)
    X = np.concatenate([hist.reshape(n, -1), np.ones((n, 1), np.float32)], 1).astype(np.float64)
    Y = (target - hist[:, -1:]).reshape(n, -1).astype(np.float64)
    A = X.T @ X + RIDGE_LAMBDA * n * np.eye(X.shape[1])
    return np.linalg.solve(A, X.T @ Y)


def _ridge_predict(W: np.ndarray, hist: np.ndarray, T: int) -> np.ndarray:
    X = np.concatenate([hist.reshape(len(hist), -1), np.ones((len(hist), 1), np.float32)], 1).astype(np.float64)
    return hist[:, -1:] + (X @ W).reshape(len(hist), T, -1)


def _paired(a: np.ndarray, b: np.ndarray) -> dict:
    """One-sided Wilcoxon signed-rank of a < b over items, with the mean and median difference."""
    d = np.asarray(a, np.float64) - np.asarray(b, np.float64)
    p = float(wilcoxon(a, b, alternative="less").pvalue) if np.any(d != 0) else 1.0
    return {
        "mean_diff": float(d.mean()),
        "median_diff": float(np.median(d)),
        "share_better": float(np.mean(d < 0)),
        "p_value": p,
        "n": int(len(d)),
    }


def _summary(pos: np.ndarray, rot: np.ndarray) -> dict:
    return {
        "pos_cm": float(pos.mean()),
        "rot_deg": float(rot.mean()),
        "pos_cm_se": float(pos.std(ddof=1) / np.sqrt(len(pos))) if len(pos) > 1 else float("nan"),
    }


@torch.no_grad()
def _condition(
    model: PlayerModel,
    sampler: ItemSampler,
    items: Items,
    n_ref: int,
    donors,
    n: int,
    seed: int,
    device,
    chunk: int = 32,
) -> dict[str, np.ndarray]:
    """Per-item errors of sampled chunks under one exemplar condition."""
    rng = np.random.default_rng([seed, 10, n_ref, donors is not None])
    out = {k: [] for k in ("best_pos", "best_rot", "mean_pos", "mean_rot", "avg_pos", "avg_rot", "code_nll", "jsd")}
    for s in range(0, len(items.play), chunk):
        it = Items(items.play[s : s + chunk], items.start[s : s + chunk])
        ex, ex_item, got = sampler.draw_exemplars(rng, it, n_ref, None if donors is None else donors[s : s + chunk])
        batch = sampler.batch(it, ex, ex_item, got).to(device)
        g = torch.Generator(device=device)
        g.manual_seed(int(np.random.SeedSequence([seed, 11, n_ref, s]).generate_state(1)[0]))
        cand = model.sample(batch, n, generator=g).cpu().numpy()  # (b, n, T, 27)
        nll, jsd = _code_fit(model, batch)
        out["code_nll"].append(nll)
        out["jsd"].append(jsd)
        true = batch.target.cpu().numpy()[:, None]
        pos, rot = _errors(cand, true)  # (b, n)
        best = np.argmin(pos, axis=1)
        out["best_pos"].append(pos[np.arange(len(best)), best])
        out["best_rot"].append(rot[np.arange(len(best)), best])
        out["mean_pos"].append(pos.mean(1))
        out["mean_rot"].append(rot.mean(1))
        ap, ar = _errors(cand.mean(1), true[:, 0])
        out["avg_pos"].append(ap)
        out["avg_rot"].append(ar)
    return {k: np.concatenate(v) for k, v in out.items()}


@torch.no_grad()
def _code_fit(model: PlayerModel, batch) -> tuple[np.ndarray, np.ndarray]:
    """Per item: NLL (nats per channel) of the true chunk's codes (the encoder's most likely) under the game
    encoder, and the JSD between the two distributions — the training objective on held-out data."""
    game = model.game_encoder(model.normalise(batch.history), batch.game, model.context(batch))  # (b, C, D)
    enc = model.encode(batch.history, batch.target)  # (b, C, D)
    logp = torch.log_softmax(game, -1).gather(-1, enc.argmax(-1, keepdim=True))[..., 0]  # (b, C)
    return (-logp.mean(-1)).cpu().numpy(), jsd_from_logits(enc, game).mean(-1).cpu().numpy()


@torch.no_grad()
def _reconstruction(
    model: PlayerModel, sampler: ItemSampler, items: Items, n_ref: int, seed: int, device, chunk: int = 64
):
    """Per-item error of the VAE: the true chunk's most likely codes decoded (with n_ref exemplars' style)."""
    rng = np.random.default_rng([seed, 14])
    pos, rot = [], []
    for s in range(0, len(items.play), chunk):
        it = Items(items.play[s : s + chunk], items.start[s : s + chunk])
        ex, ex_item, got = sampler.draw_exemplars(rng, it, n_ref)
        batch = sampler.batch(it, ex, ex_item, got).to(device)
        logits = model.encode(batch.history, batch.target)
        codes = torch.nn.functional.one_hot(logits.argmax(-1), logits.shape[-1]).to(logits.dtype)
        rec = model.decode(codes, batch.history, model.context(batch)).cpu().numpy()
        p, r = _errors(rec, batch.target.cpu().numpy())
        pos.append(p)
        rot.append(r)
    return np.concatenate(pos), np.concatenate(rot)


def _player_segments(sampler: ItemSampler, seed: int) -> tuple[np.ndarray, list[Items]]:
    """Held-out players with at least 2 exemplar plays, and PROBE_SEGMENTS random segments of each."""
    cache, refs = sampler.cache, sampler.refs
    rng = np.random.default_rng([seed, 12])
    counts = np.bincount(cache.player[refs], minlength=len(cache.player_ids))
    players = np.flatnonzero(counts >= 2)
    segments = []
    for p in players:
        pool = refs[cache.player[refs] == p]
        play = rng.choice(pool, size=PROBE_SEGMENTS, replace=len(pool) < PROBE_SEGMENTS)
        segments.append(Items(play, (rng.random(PROBE_SEGMENTS) * sampler.n_starts[play]).astype(np.int64)))
    return players, segments


@torch.no_grad()
def _token_features(model: PlayerModel, sampler: ItemSampler, segments: list[Items], device) -> np.ndarray:
    """Each player's mean style token over their segments: (P, d_game)."""
    out = []
    for it in segments:
        hist, chunk = sampler.motion(it)
        tok = model.style(
            torch.from_numpy(hist).to(device), torch.from_numpy(chunk).to(device), sampler.game(it).to(device)
        )
        out.append(tok.mean(0).cpu().numpy())
    return np.stack(out)


def _raw_features(sampler: ItemSampler, segments: list[Items]) -> np.ndarray:
    """A hand-made control: mean and std of each keyframe feature over the player's segments, (P, 54)."""
    out = []
    for it in segments:
        _, chunk = sampler.motion(it)
        flat = chunk.reshape(-1, chunk.shape[-1])
        out.append(np.concatenate([flat.mean(0), flat.std(0)]))
    return np.stack(out)


def _probe_r2(X: np.ndarray, table: pd.DataFrame, seed: int) -> dict[str, float]:
    """5-fold cross-validated R² of a standardised ridge (alpha by inner CV) per trait."""
    from sklearn.linear_model import RidgeCV
    from sklearn.model_selection import KFold, cross_val_predict
    from sklearn.pipeline import make_pipeline
    from sklearn.preprocessing import StandardScaler

    folds = KFold(5, shuffle=True, random_state=int(seed) % (2**31))
    probe = make_pipeline(StandardScaler(), RidgeCV(alphas=np.logspace(-2, 4, 13)))
    r2 = {}
    for name in PROBE_TRAITS:
        if name not in table.columns or np.std(table[name].to_numpy(np.float64)) == 0:
            continue
        y = table[name].to_numpy(np.float64)
        pred = cross_val_predict(probe, X, y, cv=folds)
        r2[name] = float(1.0 - np.sum((y - pred) ** 2) / np.sum((y - y.mean()) ** 2))
    return r2


def style_probe(model: PlayerModel, sampler: ItemSampler, traits: pd.DataFrame, seed: int, device) -> dict:
    """Cross-validated R² of a linear probe from held-out players' mean style tokens to their latent traits,
    beside two controls on the same segments: the same network untrained (its initialisation for this seed)
    and hand-made motion statistics (mean and std of the keyframe features)."""
    players, segments = _player_segments(sampler, seed)
    if len(players) < 10:
        return {"n_players": int(len(players)), "r2": {}, "note": "fewer than 10 held-out players with exemplars"}
    table = traits.set_index("player_id").loc[sampler.cache.player_ids[players]]
    torch.manual_seed(seed)
    untrained = PlayerModel(model.cfg)
    untrained.load_state_dict({k: v for k, v in model.state_dict().items() if k.startswith("feat_")}, strict=False)
    untrained.to(next(model.parameters()).device).eval()
    return {
        "n_players": int(len(players)),
        "segments_per_player": PROBE_SEGMENTS,
        "folds": 5,
        "r2": _probe_r2(_token_features(model, sampler, segments, device), table, seed),
        "r2_untrained": _probe_r2(_token_features(untrained, sampler, segments, device), table, seed),
        "r2_motion_statistics": _probe_r2(_raw_features(sampler, segments), table, seed),
    }


def validate(
    model: PlayerModel,
    sampler_val: ItemSampler,
    sampler_train: ItemSampler,
    mcfg: ModelConfig,
    tcfg: TrainConfig,
    seed: int,
    traits: pd.DataFrame | None = None,
    device="cpu",
) -> dict:
    """All validation figures as a JSON-able dict (see the module docstring)."""
    model.eval()
    rng = np.random.default_rng([seed, 9])
    need = mcfg.max_ref
    eligible = _eligible_plays(sampler_val, need)
    items = _eligible_items(eligible, sampler_val, rng, tcfg.val_items)
    donors = _donors(eligible, sampler_val, rng, items)
    hist, target = sampler_val.motion(items)
    n = tcfg.val_candidates
    res: dict = {
        "items": int(len(items.play)),
        "plays": int(len(np.unique(items.play))),
        "players": int(len(np.unique(sampler_val.cache.player[items.play]))),
        "candidates": n,
    }
    rp, rr = _reconstruction(model, sampler_val, items, need, seed, device)
    res["vae_reconstruction"] = _summary(rp, rr)
    hold_p, hold_r = _errors(np.repeat(hist[:, -1:], mcfg.chunk, axis=1), target)
    W = _ridge(sampler_train, np.random.default_rng([seed, 13]), RIDGE_ITEMS)
    mean_p, mean_r = _errors(_ridge_predict(W, hist, mcfg.chunk), target)
    res["baselines"] = {"hold_last": _summary(hold_p, hold_r), "mean_motion": _summary(mean_p, mean_r)}
    conds = {
        "n_ref_0": (0, None),
        "n_ref_1": (1, None),
        f"n_ref_{need}": (need, None),
        f"shuffled_{need}": (need, donors),
    }
    per = {name: _condition(model, sampler_val, items, k, d, n, seed, device) for name, (k, d) in conds.items()}
    res["sampled"] = {
        name: {
            f"best_of_{n}": _summary(e["best_pos"], e["best_rot"]),
            "mean_over_candidates": _summary(e["mean_pos"], e["mean_rot"]),
            "candidate_average": _summary(e["avg_pos"], e["avg_rot"]),
            "code_nll": float(e["code_nll"].mean()),
            "jsd": float(e["jsd"].mean()),
        }
        for name, e in per.items()
    }
    full, zero, shuf = per[f"n_ref_{need}"], per["n_ref_0"], per[f"shuffled_{need}"]
    res["tests"] = {
        f"best_of_{n}_vs_hold_last": _paired(full["best_pos"], hold_p),
        f"best_of_{n}_vs_mean_motion": _paired(full["best_pos"], mean_p),
        "candidate_average_vs_mean_motion": _paired(full["avg_pos"], mean_p),
        f"n_ref_{need}_vs_0_best": _paired(full["best_pos"], zero["best_pos"]),
        f"n_ref_{need}_vs_0_mean": _paired(full["mean_pos"], zero["mean_pos"]),
        f"n_ref_{need}_vs_shuffled_best": _paired(full["best_pos"], shuf["best_pos"]),
        f"n_ref_{need}_vs_shuffled_mean": _paired(full["mean_pos"], shuf["mean_pos"]),
        f"n_ref_{need}_vs_0_code_nll": _paired(full["code_nll"], zero["code_nll"]),
        f"n_ref_{need}_vs_shuffled_code_nll": _paired(full["code_nll"], shuf["code_nll"]),
        f"n_ref_{need}_vs_0_mean_rot": _paired(full["mean_rot"], zero["mean_rot"]),
        f"n_ref_{need}_vs_shuffled_mean_rot": _paired(full["mean_rot"], shuf["mean_rot"]),
    }
    res["tests_note"] = (
        "one-sided Wilcoxon signed-rank over the same items: p small means the first is lower "
        "(position error in cm unless named: _rot degrees, _code_nll nats per channel)"
    )
    if traits is not None:
        res["style_probe"] = style_probe(model, sampler_val, traits, seed, device)
    return res
