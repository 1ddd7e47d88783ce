"""The oracle player classifier: whose motion is this segment? (the style half of the paper's Q3).

A small Transformer over a gameplay segment — ``length`` consecutive 15 Hz keyframes (27-D, hands relative to
the head, per-play normalised: the player model's frame, ``generator.model.keyframes``), one token per keyframe
plus a read-out token, as the CCM's style encoder reads an exemplar's motion (``ccm.StyleEncoder``; here without
the map's objects, so only the motion can carry the player) — and an MLP head over the players it was trained on.
It is trained on held-out players' real segments; its top-k accuracy on segments *generated* for the same
players (K rollouts with N_ref 0, 1, 5) against chance (k / players) and against their real segments on other
maps says how much of each player's motion signature the rollouts carry.

Everything is seeded (``ClassifierConfig.seed``: initialisation, batches, dropout) and sized for a CPU in
seconds to minutes; nothing here reads a workspace (``psp.style`` does).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

TOP_K = tuple(range(1, 11))


@dataclass(frozen=True)
class ClassifierConfig:
    length: int = 16  # keyframes per segment (≈ 1.07 s at 15 Hz)
    d_model: int = 64
    layers: int = 2
    heads: int = 4
    ff: int = 128
    dropout: float = 0.1
    hidden: int = 128  # the MLP head's width
    steps: int = 800
    batch: int = 128
    lr: float = 2e-3
    weight_decay: float = 1e-2
    seed: int = 0


def segments(keyframes: np.ndarray, length: int, stride: int | None = None) -> np.ndarray:
    """Windows (S, length, F) of one play's keyframes (K, F), ``stride`` apart (default: not overlapping)."""
    kf = np.asarray(keyframes, np.float32)
    stride = int(stride or length)
    if len(kf) < length:
        return np.zeros((0, length, kf.shape[-1]), np.float32)
    starts = np.arange(0, len(kf) - length + 1, stride)
    return np.stack([kf[s : s + length] for s in starts])


def play_segments(
    plays: Iterable[np.ndarray], length: int, stride: int | None = None, cap: int | None = None, seed: int = 0
) -> tuple[np.ndarray, np.ndarray]:
    """Segments of several plays and the index of the play each came from; ``cap`` keeps at most that many
    segments a play (drawn for ``seed``)."""
    rng = np.random.default_rng(seed)
    segs, owner = [], []
    for i, kf in enumerate(plays):
        s = segments(kf, length, stride)
        if cap is not None and len(s) > cap:
            s = s[np.sort(rng.choice(len(s), cap, replace=False))]
        segs.append(s)
        owner.append(np.full(len(s), i, np.int64))
    if not segs:
        return np.zeros((0, length, 27), np.float32), np.zeros(0, np.int64)
    return np.concatenate(segs), np.concatenate(owner)


class PlayerClassifier(nn.Module):
    """Segment (B, L, F) → logits over players (B, n_classes)."""

    def __init__(self, cfg: ClassifierConfig, n_features: int, n_classes: int, mean: np.ndarray, std: np.ndarray):
        super().__init__()
        d = cfg.d_model
        self.cfg, self.n_classes = cfg, int(n_classes)
        self.register_buffer("mean", torch.as_tensor(mean, dtype=torch.float32))
        self.register_buffer("std", torch.as_tensor(std, dtype=torch.float32))
        self.token = nn.Sequential(nn.Linear(n_features, d), nn.GELU(), nn.Linear(d, d))
        self.readout = nn.Parameter(torch.zeros(1, 1, d))
        self.position = nn.Parameter(0.02 * torch.randn(1, cfg.length + 1, d))
        layer = nn.TransformerEncoderLayer(
            d, cfg.heads, cfg.ff, cfg.dropout, activation="gelu", batch_first=True, norm_first=True
        )
        self.stack = nn.TransformerEncoder(layer, cfg.layers, enable_nested_tensor=False)
        self.norm = nn.LayerNorm(d)
        self.head = nn.Sequential(
            nn.Linear(d, cfg.hidden), nn.GELU(), nn.Dropout(cfg.dropout), nn.Linear(cfg.hidden, n_classes)
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = (x - self.mean) / self.std  # (B, L, F)
        tok = torch.cat([self.readout.expand(len(x), -1, -1), self.token(x)], dim=1)  # (B, 1 + L, d)
        y = self.stack(tok + self.position[:, : tok.shape[1]])
        return self.head(self.norm(y[:, 0]))  # (B, n_classes)


def train_classifier(
    segs: np.ndarray, labels: np.ndarray, cfg: ClassifierConfig = ClassifierConfig(), n_classes: int | None = None
) -> PlayerClassifier:
    """Fit a classifier of ``labels`` (0…n_classes−1) on segments (N, L, F): AdamW, warm-up + cosine, seeded."""
    segs = np.asarray(segs, np.float32)
    labels = np.asarray(labels, np.int64)
    if segs.ndim != 3 or segs.shape[1] != cfg.length or len(segs) != len(labels) or not len(segs):
        raise ValueError(f"expected segments (N, {cfg.length}, F) and N labels, got {segs.shape} and {labels.shape}")
    n_classes = int(n_classes if n_classes is not None else labels.max() + 1)
    flat = segs.reshape(-1, segs.shape[-1])
    mean, std = flat.mean(0), np.maximum(flat.std(0), 1e-3)
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(cfg.seed)
        model = PlayerClassifier(cfg, segs.shape[-1], n_classes, mean, std)
        opt = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
        warm = max(1, cfg.steps // 20)
        sched = torch.optim.lr_scheduler.LambdaLR(
            opt, lambda s: min(1.0, (s + 1) / warm) * 0.5 * (1 + np.cos(np.pi * min(1.0, s / max(1, cfg.steps))))
        )
        rng = np.random.default_rng(cfg.seed)
        x, y = torch.from_numpy(segs), torch.from_numpy(labels)
        model.train()
        for _ in range(cfg.steps):
            idx = torch.from_numpy(rng.integers(0, len(segs), min(cfg.batch, len(segs))))
            loss = nn.functional.cross_entropy(model(x[idx]), y[idx])
            opt.zero_grad(set_to_none=True)
            loss.backward()
            nn.utils.clip_grad_norm_(model.parameters(), 1.0)
            opt.step()
            sched.step()
    model.eval()
    return model


@torch.no_grad()
def predict_logits(model: PlayerClassifier, segs: np.ndarray, batch: int = 512) -> np.ndarray:
    """Logits (N, n_classes) of segments (N, L, F)."""
    model.eval()
    x = torch.from_numpy(np.asarray(segs, np.float32))
    if not len(x):
        return np.zeros((0, model.n_classes), np.float32)
    return torch.cat([model(x[i : i + batch]) for i in range(0, len(x), batch)]).numpy()


def topk_accuracy(logits: np.ndarray, labels: np.ndarray, ks: Iterable[int] = TOP_K) -> dict[int, float]:
    """Share of rows whose label is among their ``k`` highest logits, per k (NaN without rows)."""
    logits, labels = np.asarray(logits, float), np.asarray(labels, np.int64)
    if not len(labels):
        return {int(k): float("nan") for k in ks}
    # rank of the true class: how many classes score strictly higher (ties count against the truth)
    true = logits[np.arange(len(labels)), labels][:, None]
    rank = (logits > true).sum(1) + ((logits == true).sum(1) - 1)
    return {int(k): float((rank < k).mean()) for k in ks}


def group_logits(logits: np.ndarray, groups: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean log-softmax per group (a whole trajectory's vote over its segments): (groups, G × n_classes)."""
    lp = torch.log_softmax(torch.as_tensor(np.asarray(logits, np.float32)), dim=1).numpy()
    keys, inv = np.unique(np.asarray(groups), return_inverse=True)
    out = np.zeros((len(keys), lp.shape[1]))
    np.add.at(out, inv, lp)
    return keys, out / np.bincount(inv)[:, None]


def chance(n_classes: int, ks: Iterable[int] = TOP_K) -> dict[int, float]:
    """Top-k accuracy of a uniform guess: k / classes (capped at 1)."""
    return {int(k): min(1.0, k / max(1, n_classes)) for k in ks}
