"""Inputs of the window-reward equivalence test (tests/test_torchsaber_reward_equiv.py), shared with the
script that froze the reference figures (tests/data/window_reward_ref.npz) from the implementation before the
2026-12-12 speed-up. Deterministic: every perturbation comes from a seeded numpy generator."""

from __future__ import annotations

import numpy as np

STARTS = (30.0, 60.0, 100.0, 150.0, 186.0, 215.0)  # window starts (s) on king-for-a-day ExpertPlus
T = 64  # frames per window
C = 32  # candidates per window
LAMBDAS = (1.0, 1.0)


def candidate_poses(poses: np.ndarray, f0: int, seed: int) -> np.ndarray:
    """(C, T, 3, 7) float32: the replay's window plus perturbed copies — smooth hand drifts of growing size,
    some shifted by a few frames (cuts early / late / missed), some with a jittered head."""
    g = np.random.default_rng(seed)
    out = np.empty((C, T, 3, 7), np.float32)
    for c in range(C):
        shift = 0 if c % 4 != 3 else int(g.integers(-6, 7))
        p = poses[f0 + shift : f0 + shift + T].astype(np.float32).copy()
        if c:
            scale = 0.001 * (1 + c % 8)
            drift = np.cumsum(g.normal(0, scale, (T, 2, 3)), 0)
            p[:, 1:, :3] += np.clip(drift, -0.3, 0.3).astype(np.float32)
            if c % 5 == 2:
                p[:, 1:, 3:] += g.normal(0, 0.05, (T, 2, 4)).astype(np.float32)  # turned blades
                p[:, 1:, 3:] /= np.linalg.norm(p[:, 1:, 3:], axis=-1, keepdims=True)
            if c % 7 == 4:
                p[:, 0, :3] += g.normal(0, 0.1, 3).astype(np.float32)
        out[c] = p
    return out
