"""The simulator after the 2026-12-14 speed-up equals the implementation before it, in every cut mode.

tests/data/simulate_variants_ref.npz holds the per-note outcomes, ratings, cut times and cut distances that
the implementation at commit bd13e38 (before the components-first rewrite of cuts.py and rating.py) gave on
king-for-a-day ExpertPlus for the configurations below: the default, and the modes the replay tests do not
reach — keypoints swept along their own paths with the note moving along ("relative"), the direction judged
in the rolled note frame only ("roll"), no sweep between frames, and a bad-cut cube too big for its
prefilter sphere to nest in the good-cut box's (the two-sphere prefilter). The rewrite only changes the
memory layout and the order of float operations, so outcomes must be identical and the numbers equal to
float32 rounding: ratings within 1e-5 (0.001 points), cut times within 1e-6 s, distances within 1e-5 m.

Regenerate (only if the simulator's rules change on purpose): ``python tests/test_torchsaber_variants_equiv.py``.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from generator.torchsaber.types import OUTCOME_GOOD

REF = Path(__file__).parent / "data" / "simulate_variants_ref.npz"
VARIANTS = {
    "default": {},
    "relative": {"swept": "quad", "note_motion": "relative"},
    "roll": {"direction_frame": "roll"},
    "nosweep": {"sweep": False},
    "twosphere": {"bad_box": 0.6},
}


def simulate_variants(data: Path) -> dict[str, np.ndarray]:
    from generator.beatmap import load_beatmap
    from generator.replay import read_bsor
    from generator.torchsaber import simulate
    from generator.torchsaber.cuts import CutConfig
    from generator.torchsaber.simulate import SimConfig

    bm = load_beatmap(data / "maps" / "king-for-a-day", "ExpertPlus")
    rec = read_bsor(data / "replays" / "king-for-a-day-expertplus.bsor")
    out = {}
    for name, kw in VARIANTS.items():
        r = simulate(bm, rec, device="cpu", config=SimConfig(cut=CutConfig(**kw)))
        out[f"{name}_outcome"] = np.asarray(r.outcome, np.int8)
        out[f"{name}_pre"] = np.asarray(r.pre, np.float32)
        out[f"{name}_post"] = np.asarray(r.post, np.float32)
        out[f"{name}_lead"] = np.asarray(r.cut_time - bm.notes.time, np.float32)  # NaN for misses
        out[f"{name}_distance"] = np.asarray(r.cut_distance, np.float32)
    return out


def test_simulate_matches_frozen_reference_in_every_cut_mode(real_data):
    ref = np.load(REF)
    got = simulate_variants(real_data)
    for name in VARIANTS:
        o = ref[f"{name}_outcome"]
        np.testing.assert_array_equal(got[f"{name}_outcome"], o, err_msg=name)
        for field, tol in (("pre", 1e-5), ("post", 1e-5), ("lead", 1e-6), ("distance", 1e-5)):
            np.testing.assert_allclose(
                got[f"{name}_{field}"], ref[f"{name}_{field}"], rtol=0, atol=tol, err_msg=f"{name} {field}"
            )
    # the modes differ from each other (the reference is not one configuration five times)
    assert len({ref[f"{n}_outcome"].tobytes() + ref[f"{n}_pre"].tobytes() for n in VARIANTS}) == len(VARIANTS)
    # and the replay's misses and bad cuts are in it (king-for-a-day has 13 recorded failures)
    assert (ref["default_outcome"] != OUTCOME_GOOD).sum() >= 10


if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    from conftest import real_data_dir

    root = real_data_dir()
    if not (root / "README.md").exists():
        pytest.exit(f"real data not found at {root}")
    np.savez_compressed(REF, **simulate_variants(root))
    print(f"wrote {REF}")
