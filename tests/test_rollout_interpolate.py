"""Keyframes → 60 Hz poses: keyframes land on their frames, and re-keyed human play keeps its score."""

from __future__ import annotations

import numpy as np

from generator.model.keyframes import keyframe_features
from generator.replay.features import matrix_to_quat, quat_to_matrix
from generator.replay.normalise import denormalise_poses, normalise_poses
from generator.replay.resample import make_sign_continuous, slerp
from generator.rollout.interpolate import chunk_frames, interpolate, keyframe_poses
from generator.world import WorldReader
from generator.world.scoring import score_plays
from psp.workspace import Workspace


def _same_rotation(q0, q1, atol=1e-6):
    return np.allclose(quat_to_matrix(q0), quat_to_matrix(q1), atol=atol)


def test_matrix_to_quat_inverts_quat_to_matrix():
    rng = np.random.default_rng(0)
    q = rng.standard_normal((2000, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q[:5] = [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1], [0.7071068, 0, 0.7071068, 0]]  # 180° turns too
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    back = matrix_to_quat(quat_to_matrix(q))
    assert np.all(back[:, 3] >= 0) and _same_rotation(back, q, 1e-9)


def test_keyframe_k_of_chunk_c_sits_at_frame_64c_plus_4k():
    rng = np.random.default_rng(1)
    T, stride = 16, 4
    q = rng.standard_normal((1 + 3 * T, 3, 4))
    kf = np.concatenate([rng.normal(0, 0.3, (1 + 3 * T, 3, 3)), q / np.linalg.norm(q, axis=-1, keepdims=True)], -1)
    # chunk 0's history keyframe sits at frame −4; chunks c = 0, 1, 2 are emitted one after another
    frames = np.concatenate([chunk_frames(kf[c * T], kf[1 + c * T : 1 + (c + 1) * T], stride) for c in range(3)])
    assert frames.shape == (3 * T * stride, 3, 7)
    for c in range(3):
        for k in range(T):
            f = 64 * c + 4 * k + 3  # frame index in `frames`, which starts at song frame −3
            np.testing.assert_allclose(frames[f, :, :3], kf[1 + c * T + k, :, :3], atol=1e-12)
            assert _same_rotation(frames[f, :, 3:], kf[1 + c * T + k, :, 3:])
    # the emitted trajectory is the scored path: one interpolation of all keyframes gives the same frames
    whole = interpolate(kf, stride)[1:]
    np.testing.assert_allclose(whole[..., :3], frames[..., :3], atol=1e-12)
    assert _same_rotation(whole[..., 3:], frames[..., 3:])


def _slerp_reference(poses: np.ndarray, stride: int) -> np.ndarray:
    """The interpolation as it was before slerp's per-pair work was shared: ``resample.slerp`` at every frame."""
    p = np.asarray(poses, np.float64)
    q = np.moveaxis(make_sign_continuous(np.moveaxis(p[..., 3:], -3, -2)), -2, -3)
    a = np.arange(stride) / stride
    lo, hi = p[..., :-1, None, :, :], p[..., 1:, None, :, :]
    pos = lo[..., :3] + a[:, None, None] * (hi[..., :3] - lo[..., :3])
    frac = np.broadcast_to(a[:, None], pos.shape[:-1])
    shape = frac.shape + (4,)
    rot = slerp(np.broadcast_to(q[..., :-1, None, :, :], shape), np.broadcast_to(q[..., 1:, None, :, :], shape), frac)
    mid = np.concatenate([pos, rot], -1)
    mid = mid.reshape(mid.shape[:-4] + (-1, 3, 7))
    return np.concatenate([mid, np.concatenate([p[..., -1:, :, :3], q[..., -1:, :, :]], -1)], axis=-3)


def test_interpolation_is_bit_identical_to_slerp_at_every_frame():
    """The rollout's interpolation finds each keyframe pair's arc once; its frames equal slerp's frame by frame,
    bit for bit, including repeated keyframes (the small-angle branch) and sign-flipped quaternions."""
    rng = np.random.default_rng(2)
    q = rng.standard_normal((4, 32, 17, 3, 4))
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    q[0, 0, 5], q[0, 1, 5], q[0, 2, 6] = q[0, 0, 4], -q[0, 1, 4], q[0, 2, 5] + 1e-9
    kf = np.concatenate([rng.normal(0, 0.3, (4, 32, 17, 3, 3)), q], -1)
    for stride in (1, 4, 5):
        assert np.array_equal(interpolate(kf, stride), _slerp_reference(kf, stride))
    prev, chunk = kf[:, :, 0], kf[:, :, 1:]
    assert np.array_equal(chunk_frames(prev[:, :, None], chunk, 4), _slerp_reference(kf, 4)[..., 1:, :, :])


def test_rekeyed_human_play_keeps_its_score(mini_world):
    """World plays → 15 Hz keyframes → back to 60 Hz: TorchSaber's score stays within the 15 Hz ceiling."""
    reader = WorldReader.open(Workspace.at(mini_world).world_paths())
    plays = reader.play_table()
    busy = plays.groupby("map_id")["player_id"].apply(list)
    busy = busy[busy.map(len) >= 4].head(6)
    true, rekeyed = [], []
    for map_id, players in busy.items():
        bm = reader.beatmap(map_id)
        poses, times, heights = reader.map_trajectories(map_id, players, bm)
        back = []
        for i, h in enumerate(heights):
            norm, params = normalise_poses(poses[i], h)
            kp = keyframe_poses(keyframe_features(norm, 4))
            frames = interpolate(kp, 4)
            frames = np.concatenate([frames, np.repeat(frames[-1:], len(times) - len(frames), 0)])[: len(times)]
            back.append(denormalise_poses(frames, params))
        true += [r.score for r in score_plays(bm, poses, times, heights, players, map_id)]
        rekeyed += [r.score for r in score_plays(bm, np.stack(back), times, heights, players, map_id)]
    true, rekeyed = np.array(true), np.array(rekeyed)
    assert len(true) >= 20
    assert np.mean(np.abs(true - rekeyed)) < 0.05  # GENERATOR.md: MAE 0.027 at stride 4
    assert np.corrcoef(true, rekeyed)[0, 1] > 0.9  # GENERATOR.md: r 0.984
