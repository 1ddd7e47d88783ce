"""How much of a held-out player's skill their style tokens carry, by how much of their motion the probe sees.

The validation's probe (``generator.model.validate.style_probe``) averages each held-out player's style tokens
over ``PROBE_SEGMENTS`` = 8 random exemplar segments (one chunk, about 1.07 s, each) and fits a 5-fold ridge to
their latent traits. This script reruns that probe on a trained workspace's model with other segment counts,
beside its two controls (the same network untrained, hand-made motion statistics), and prints R² for skill and
the other traits. It also prints the ceiling that the world's own traits set: the cross-validated R² of skill
from every other latent trait (a linear fit).

    .venv/bin/python benchmarks/style_probe.py --workspace WS --segments 8,16,32
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

import numpy as np  # noqa: E402

from generator.model import validate as V  # noqa: E402
from generator.model.sampler import ItemSampler  # noqa: E402
from psp.playermodel import grid_split, load_player_model  # noqa: E402
from psp.workspace import Workspace  # noqa: E402

SHOWN = ("skill", "timing_sd", "spatial_sd", "swing_rate", "arm_gain", "height")


def trait_ceiling(traits, seed: int) -> float:
    """Cross-validated R² of skill from every other latent trait (the probe's standardised ridge, 5 folds)."""
    from sklearn.linear_model import RidgeCV
    from sklearn.model_selection import KFold, cross_val_predict
    from sklearn.pipeline import make_pipeline
    from sklearn.preprocessing import StandardScaler

    cols = [c for c in traits.columns if c not in ("player_id", "skill")]
    y = traits["skill"].to_numpy(np.float64)
    probe = make_pipeline(StandardScaler(), RidgeCV(alphas=np.logspace(-2, 4, 13)))
    pred = cross_val_predict(probe, traits[cols].to_numpy(np.float64), y, cv=KFold(5, shuffle=True, random_state=seed))
    return float(1.0 - np.sum((y - pred) ** 2) / np.sum((y - y.mean()) ** 2))


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--workspace", type=Path, required=True, help="a world workspace with a trained player model")
    p.add_argument("--segments", default="8,16,32", help="segments a player, comma list (the validation uses 8)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", type=Path, default=None, help="also write the figures here")
    args = p.parse_args(argv)
    ws = Workspace.at(args.workspace)
    model, _, cache, reader = load_player_model(ws, grid_split(ws))
    sampler = ItemSampler(cache, model.cfg, "val", "ref")
    players = reader.players
    out = {"trait_ceiling_skill": trait_ceiling(players, args.seed), "probes": []}
    print(f"skill from the other latent traits (linear, 5-fold): R² {out['trait_ceiling_skill']:.3f}")
    for n in [int(s) for s in args.segments.split(",")]:
        V.PROBE_SEGMENTS = n
        t0 = time.perf_counter()
        res = V.style_probe(model, sampler, players, args.seed, "cpu")
        res["seconds"] = round(time.perf_counter() - t0, 1)
        out["probes"].append(res)
        for key in ("r2", "r2_untrained", "r2_motion_statistics"):
            shown = "  ".join(f"{t} {res[key].get(t, float('nan')):.3f}" for t in SHOWN)
            print(f"{n:>3} segments  {key:<21} {shown}", flush=True)
    if args.json:
        args.json.write_text(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
