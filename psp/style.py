"""Style recognition on a workspace (``psp report --style``): the oracle player classifier's top-k accuracy.

The classifier (``generator.model.classifier``) is trained on the held-out players' real segments on the maps
that are not held out (their ``ref`` plays in the player model's cache: the plays their exemplars come from),
then asked who plays

* their real plays on the held-out maps (``val`` plays: the real reference), and
* the K rollouts generated for them on those maps, per selection rule and N_ref (0, 1, 5; own exemplars), read
  from the K runs' kept keyframes (the runs WS/synthetic/K.json lists, finished shards only),

per segment and per whole trajectory (the mean log-probability over its segments), against chance (k / players).
Results go to ``style_path(ws)`` (JSON), which the report reads; nothing is drawn here.
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, replace

import numpy as np
import pandas as pd

from generator.errors import WorkspaceError
from generator.io import file_digest, stored_json, write_json_atomic
from generator.model.classifier import (
    TOP_K,
    ClassifierConfig,
    chance,
    group_logits,
    play_segments,
    predict_logits,
    topk_accuracy,
    train_classifier,
)
from generator.rollout.grid import shard_path
from psp.physics_generate import kept_jobs
from psp.playermodel import load_generator
from psp.report_files import style_path
from psp.workspace import Workspace

N_REFS = (0, 1, 5)
MIN_REF_PLAYS = 2
SEGMENT_CAP = 12  # segments a play at most (drawn for the seed), so long plays do not outvote short ones


def _play_keyframes(cache, plays: np.ndarray) -> list[np.ndarray]:
    return [np.asarray(cache.keyframes[cache.kf_off[p] : cache.kf_off[p + 1]], np.float32) for p in plays]


def generated_keyframes(ws: Workspace, players: set[str], n_refs=N_REFS) -> pd.DataFrame:
    """The kept K rollouts of ``players`` with own exemplars and N_ref in ``n_refs``: one row per job (player_id,
    map_id, n_ref, selection, seed, keyframes)."""
    meta = ws.synthetic_meta("K")
    if not meta.exists():
        raise WorkspaceError("no K rollouts to recognise", file=meta, hint="psp generate --workspace WS --synthetic K")
    runs = json.loads(meta.read_text()).get("runs", [])
    found = [kept_jobs(ws.synthetic_runs("K") / run, run) for run in runs]
    jobs = pd.concat([f for f in found if f is not None and len(f)] or [pd.DataFrame()], ignore_index=True)
    if not len(jobs):
        return pd.DataFrame(columns=["player_id", "map_id", "n_ref", "selection", "seed", "keyframes"])
    jobs = jobs[
        (jobs["exemplars"] == "own")
        & jobs["n_ref"].isin(n_refs)
        & jobs["player_id"].isin(players)
        & (jobs["selection"] != "argmax")
    ]
    jobs = jobs.sort_values(["n_traj"]).drop_duplicates(
        ["player_id", "map_id", "n_ref", "selection", "seed"], keep="last"
    )
    out = []
    for (run, shard), g in jobs.groupby([jobs["k_run"], jobs["k_job"] // _shard_size(ws, jobs)], sort=False):
        d = ws.synthetic_runs("K") / run
        size = int(json.loads((d / "plan.json").read_text())["shard_size"])
        with np.load(shard_path(d, int(g["k_job"].iloc[0]) // size)) as z:
            where = {int(j): i for i, j in enumerate(z["job"])}
            for r in g.itertuples():
                i = where[int(r.k_job)]
                out.append(
                    {
                        "player_id": r.player_id,
                        "map_id": r.map_id,
                        "n_ref": int(r.n_ref),
                        "selection": r.selection,
                        "seed": int(r.seed),
                        "keyframes": np.asarray(z["keyframes"][z["kf_off"][i] : z["kf_off"][i + 1]], np.float32),
                    }
                )
    return pd.DataFrame(out)


def _shard_size(ws: Workspace, jobs: pd.DataFrame) -> pd.Series:
    sizes = {
        run: int(json.loads((ws.synthetic_runs("K") / run / "plan.json").read_text())["shard_size"])
        for run in jobs["k_run"].unique()
    }
    return jobs["k_run"].map(sizes)


def evaluate(model, plays: list[np.ndarray], labels: np.ndarray, cfg, seed: int) -> dict:
    """Top-k per segment and per trajectory of ``plays`` (keyframes) whose players are ``labels``."""
    segs, owner = play_segments(plays, cfg.length, cap=SEGMENT_CAP, seed=seed)
    if not len(segs):
        return {"segments": 0, "trajectories": 0}
    logits = predict_logits(model, segs)
    keys, votes = group_logits(logits, owner)
    return {
        "segments": int(len(segs)),
        "trajectories": int(len(keys)),
        "topk": topk_accuracy(logits, labels[owner]),
        "topk_trajectory": topk_accuracy(votes, labels[keys]),
    }


def style_recognition(
    ws: Workspace, cfg: ClassifierConfig | None = None, n_refs=N_REFS, steps: int | None = None
) -> dict:
    """Train the classifier (``cfg``, default ClassifierConfig(); ``steps`` overrides its training steps) on the
    held-out players' ref plays and score real and generated segments; returns (and writes to
    :func:`psp.report_files.style_path`) the answer as a JSON-able dict."""
    cfg = cfg or ClassifierConfig()
    if steps is not None:
        cfg = replace(cfg, steps=int(steps))

    t0 = time.perf_counter()
    _, _, cache, _, digest = load_generator(ws)
    inputs = _inputs(ws, digest, cfg, n_refs)
    stored = stored_json(style_path(ws), "inputs", inputs)  # a rerun of psp report --style skips the training
    if stored is not None:
        return {**stored, "reused": True}
    ref = cache.plays_of("ref")
    counts = pd.Series(cache.player[ref]).value_counts()
    classes = np.sort(counts[counts >= MIN_REF_PLAYS].index.to_numpy())
    if len(classes) < 2:
        raise WorkspaceError(
            f"style recognition needs ≥ 2 held-out players with ≥ {MIN_REF_PLAYS} ref plays",
            file=ws.root,
            hint="a larger world (psp world --scale ...)",
        )
    label = {int(p): i for i, p in enumerate(classes)}
    names = {i: str(cache.player_ids[p]) for p, i in label.items()}
    train = ref[np.isin(cache.player[ref], classes)]
    segs, owner = play_segments(_play_keyframes(cache, train), cfg.length, cap=SEGMENT_CAP, seed=cfg.seed)
    y = np.array([label[int(cache.player[p])] for p in train])[owner]
    model = train_classifier(segs, y, cfg, n_classes=len(classes))
    sets = [
        {
            "set": "real, held-out players' ref plays (training)",
            "kind": "train",
            **evaluate(
                model,
                _play_keyframes(cache, train),
                np.array([label[int(cache.player[p])] for p in train]),
                cfg,
                cfg.seed,
            ),
        }
    ]
    val = cache.plays_of("val")
    val = val[np.isin(cache.player[val], classes)]
    sets.append(
        {
            "set": "real, held-out maps",
            "kind": "real",
            **evaluate(
                model, _play_keyframes(cache, val), np.array([label[int(cache.player[p])] for p in val]), cfg, cfg.seed
            ),
        }
    )
    index = {v: k for k, v in names.items()}
    gen = generated_keyframes(ws, set(index), n_refs)
    for (sel, n_ref), g in gen.groupby(["selection", "n_ref"], sort=True) if len(gen) else []:
        sets.append(
            {
                "set": f"K N_ref={int(n_ref)} ({sel})",
                "kind": "generated",
                "n_ref": int(n_ref),
                "selection": sel,
                **evaluate(model, list(g["keyframes"]), g["player_id"].map(index).to_numpy(np.int64), cfg, cfg.seed),
            }
        )
    out = {
        "players": int(len(classes)),
        "chance": chance(len(classes), TOP_K),
        "sets": sets,
        "train_segments": int(len(segs)),
        "config": asdict(cfg),
        "checkpoint": digest,
        "seconds": round(time.perf_counter() - t0, 1),
        "inputs": inputs,
    }
    write_json_atomic(style_path(ws), out)
    return {**out, "reused": False}


def _inputs(ws: Workspace, checkpoint: str, cfg: ClassifierConfig, n_refs) -> dict:
    """What the answer is made of: the player model, the K rollouts (their table and run list), the classifier's
    settings and the N_ref values; the same inputs give the same answer (every draw is seeded)."""
    k = {"k_meta": file_digest(ws.synthetic_meta("K")), "k_rows": file_digest(ws.synthetic_csv("K"))}
    return json.loads(json.dumps({"checkpoint": checkpoint, **k, "config": asdict(cfg), "n_refs": list(n_refs)}))
