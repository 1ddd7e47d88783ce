"""generator.torchsaber — a batched PyTorch Beat Saber simulator calibrated on real replays.

Public API:
    simulate(beatmap, recording, *, device=None, config=None) -> SimResult
    simulate_batch(beatmap, poses (C, F, 3, 7), times (F,), height, *, jump_distance=None,
                   left_handed=False, device=None, config=None) -> list[SimResult]
    prepare_scene(beatmap, height, jump_distance=None, device=None) -> Scene   (geometry, once per map)
    Scene.window(lo, hi) -> Scene   (the objects that can count at song times [lo, hi])
    judge(scene, poses (J, C, F, 3, 7), times (J, F), config=None, *, note_mask=None, bomb_mask=None,
          context_frames=0, cut_points=False) -> Verdicts   (the one step: contacts → verdicts →
          ratings → swing score, bombs, walls; run_scene and window_reward both apply it)
    run_scene(scene, poses (J, C, F, 3, 7), times (J, F), config=None) -> BatchResult (judge + outcome tables)
    window_reward(scene, poses (J, C, T, 3, 7), frame_times (J, T), lambdas, config=None,
                  context_frames=0) -> (J, C)
    explain(beatmap, recording, *, device=None, config=None) -> pandas.DataFrame   (one row per note: why it
          got its verdict, with the replay's recorded verdict; disagreements(df) keeps the differing rows)
    SimConfig, CutConfig, Lambdas; SimResult and OUTCOME_* (types)
Modules: placement (where objects are), collide (slab/sphere tests), cuts (first contacts and
verdicts), walls (head vs walls), rating (swing ratings), scoring (game points), scene (Scene,
prepare_scene), step (judge), simulate, reward, explainer (explain: per-note reasons).
"""

from generator.torchsaber.cuts import CutConfig
from generator.torchsaber.reward import Lambdas, window_reward
from generator.torchsaber.scene import Scene, prepare_scene
from generator.torchsaber.simulate import BatchResult, mirror_poses, run_scene, simulate, simulate_batch
from generator.torchsaber.step import SimConfig, Verdicts, judge
from generator.torchsaber.types import OUTCOME_BAD, OUTCOME_GOOD, OUTCOME_MISS, OUTCOME_NAMES, SimResult

__all__ = [
    "simulate",
    "simulate_batch",
    "explain",
    "disagreements",
    "prepare_scene",
    "run_scene",
    "judge",
    "window_reward",
    "SimConfig",
    "CutConfig",
    "Lambdas",
    "Scene",
    "Verdicts",
    "BatchResult",
    "SimResult",
    "mirror_poses",
    "OUTCOME_GOOD",
    "OUTCOME_BAD",
    "OUTCOME_MISS",
    "OUTCOME_NAMES",
]


def __getattr__(name: str):
    """``explain`` and ``disagreements`` load on first use (they bring pandas, which the simulator does not need)."""
    if name in ("explain", "disagreements"):
        import importlib

        return getattr(importlib.import_module("generator.torchsaber.explainer"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
