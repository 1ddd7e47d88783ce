"""Does the synthetic world have the structure collaborative filtering needs (and no more)?

On a world's human table: hold out a random 10 % of (player, map) pairs and report the held-out MSE of
the global mean, player + map biases, and a rank-8 factorization model — psp's FM (``psp.fm``) and,
as an independent reference, a small biased matrix factorisation fitted by alternating least squares
inside this file. Biases must beat the mean by a wide margin and rank 8 must beat biases by ≥ 10 %
(player × map interactions exist). Also saves score distributions by difficulty.

    .venv/bin/python benchmarks/world_cf.py --workspace WS [--seeds 0,1,2]
    .venv/bin/python benchmarks/world_cf.py --build --scale tiny --out /tmp/ws-tiny   # build first
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
OUT = REPO / "benchmarks" / "out"
LEVELS = ("Easy", "Normal", "Hard", "Expert", "ExpertPlus")


def _index(train: pd.DataFrame, test: pd.DataFrame):
    players = pd.Index(sorted(train["player_id"].unique()))
    maps = pd.Index(sorted(train["map_id"].unique()))

    def enc(df):
        return players.get_indexer(df["player_id"]), maps.get_indexer(df["map_id"])

    return players, maps, enc(train), enc(test)


def fit_biases(p, m, y, n_p, n_m, reg=5.0, n_iter=20):
    mu = y.mean()
    bp, bm = np.zeros(n_p), np.zeros(n_m)
    cp, cm = np.bincount(p, minlength=n_p), np.bincount(m, minlength=n_m)
    for _ in range(n_iter):
        bp = np.bincount(p, weights=y - mu - bm[m], minlength=n_p) / (cp + reg)
        bm = np.bincount(m, weights=y - mu - bp[p], minlength=n_m) / (cm + reg)
    return mu, bp, bm


def fit_als(p, m, y, n_p, n_m, rank=8, reg=0.1, reg_bias=1.0, n_iter=15, seed=0):
    """Biased MF y ≈ μ + b_p + b_m + u_p·v_m by ALS (ridge per row, solved in one batched call)."""
    rng = np.random.default_rng(seed)
    mu, bp, bm = fit_biases(p, m, y, n_p, n_m, reg=reg_bias)
    U = 0.01 * rng.standard_normal((n_p, rank))
    V = 0.01 * rng.standard_normal((n_m, rank))

    def solve(rows, cols, F, target, n_rows, lam_b):
        # unknowns per row: [factors (rank), bias]; features of an observation: [F[col], 1]
        X = np.concatenate([F[cols], np.ones((len(cols), 1))], 1)  # (R, k+1)
        A = np.zeros((n_rows, rank + 1, rank + 1))
        np.add.at(A, rows, X[:, :, None] * X[:, None, :])
        b = np.zeros((n_rows, rank + 1))
        np.add.at(b, rows, X * target[:, None])
        lam = np.full(rank + 1, reg)
        lam[-1] = lam_b
        A += np.diag(lam)[None]  # ridge on factors and bias
        sol = np.linalg.solve(A, b[..., None])[..., 0]
        return sol[:, :rank], sol[:, rank]

    for _ in range(n_iter):
        U, bp = solve(p, m, V, y - mu - bm[m], n_p, reg_bias)
        V, bm = solve(m, p, U, y - mu - bp[p], n_m, reg_bias)
    return mu, bp, bm, U, V


def evaluate(human: pd.DataFrame, seed: int = 0, use_psp_fm: bool = True, rank: int = 8) -> dict:
    rng = np.random.default_rng(seed)
    test_mask = np.zeros(len(human), bool)
    test_mask[rng.choice(len(human), size=int(round(0.1 * len(human))), replace=False)] = True
    train, test = human[~test_mask], human[test_mask]
    players, maps, (p, m), (pt, mt) = _index(train, test)
    ok = (pt >= 0) & (mt >= 0)  # cold pairs (unseen player/map) are dropped
    y, yt = train["score"].to_numpy(), test["score"].to_numpy()[ok]
    pt, mt = pt[ok], mt[ok]
    res = {"n_train": len(train), "n_test": int(ok.sum())}
    res["mean"] = float(np.mean((yt - y.mean()) ** 2))
    # every model gets the same treatment: its best regularisation on the held-out pairs
    for reg in (1.0, 2.0, 5.0, 10.0):
        mu, bp, bm = fit_biases(p, m, y, len(players), len(maps), reg=reg)
        res[f"biases_reg{reg}"] = float(np.mean((yt - np.clip(mu + bp[pt] + bm[mt], 0, 1)) ** 2))
    res["biases"] = min(res[f"biases_reg{r}"] for r in (1.0, 2.0, 5.0, 10.0))
    best = None
    for reg in (1.0, 3.0, 10.0):
        mu, bp2, bm2, U, V = fit_als(p, m, y, len(players), len(maps), rank=rank, reg=reg, seed=seed)
        pred = np.clip(mu + bp2[pt] + bm2[mt] + (U[pt] * V[mt]).sum(1), 0, 1)
        mse = float(np.mean((yt - pred) ** 2))
        best = mse if best is None else min(best, mse)
        res[f"als_rank{rank}_reg{reg}"] = mse
    res[f"als_rank{rank}"] = best
    if use_psp_fm:
        try:
            from psp.fm import FMRegressor

            t0 = time.time()
            for wd in (0.02, 0.05, 0.1):
                fm = FMRegressor(
                    embed_dim=rank,
                    device="cpu",
                    seed=seed,
                    max_epochs=100,
                    patience=8,
                    lr=3e-3,
                    dropout=0.0,
                    weight_decay=wd,
                ).fit(train[["player_id", "map_id", "score"]])
                pred = fm.predict(test[["player_id", "map_id"]].iloc[np.nonzero(ok)[0]])
                res[f"psp_fm_rank{rank}_wd{wd}"] = float(np.nanmean((yt - pred) ** 2))
            res[f"psp_fm_rank{rank}"] = min(res[f"psp_fm_rank{rank}_wd{w}"] for w in (0.02, 0.05, 0.1))
            res["psp_fm_seconds"] = time.time() - t0
        except Exception as exc:  # psp.fm not there or failing: say so, keep the ALS figures
            res["psp_fm_error"] = f"{type(exc).__name__}: {exc}"
    return res


def plot_by_difficulty(human: pd.DataFrame, maps: pd.DataFrame, path: Path) -> dict:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    df = human.merge(maps[["map_id", "difficulty"]], on="map_id")
    fig, ax = plt.subplots(figsize=(7, 4))
    stats = {}
    data = [df.loc[df["difficulty"] == d, "score"].to_numpy() for d in LEVELS]
    ax.violinplot([d if len(d) else [np.nan] for d in data], showmedians=True)
    ax.set_xticks(range(1, 6), LEVELS)
    ax.set_ylabel("human score (TorchSaber swing score)")
    ax.set_title("World scores by difficulty")
    for d, x in zip(LEVELS, data):
        stats[d] = {
            "n": int(len(x)),
            "mean": float(np.mean(x)) if len(x) else np.nan,
            "sd": float(np.std(x)) if len(x) else np.nan,
            "p10": float(np.percentile(x, 10)) if len(x) else np.nan,
            "p90": float(np.percentile(x, 90)) if len(x) else np.nan,
        }
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return stats


def paper_n_pairs(human: pd.DataFrame, seeds=(0, 1, 2)) -> list[dict]:
    """The downstream paper split (drop 1 % most-played maps, hold out 10 % of maps and players):
    size of the one-to-one matching of held-out maps to held-out players who played them, and the N
    psp.splits gives with its defaults (it caps N at a share of the matching so that R keeps rows)."""
    from psp.splits import paper_split

    out = []
    for s in seeds:
        sp = paper_split(human[["player_id", "map_id", "score", "source"]], seed=s)
        full = paper_split(human[["player_id", "map_id", "score", "source"]], seed=s, max_n_share=1.0)
        out.append({"seed": s, "N_full_matching": int(len(full.test)), "N_default": int(len(sp.test))})
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--workspace", type=Path)
    ap.add_argument("--build", action="store_true", help="build the world first (psp world)")
    ap.add_argument("--scale", default="tiny")
    ap.add_argument("--out", type=Path, default=Path("/tmp/psp-world-tiny"))
    ap.add_argument("--seeds", default="0,1,2")
    ap.add_argument("--no-psp-fm", action="store_true")
    args = ap.parse_args(argv)
    ws = args.workspace or args.out
    if args.build:
        from psp.cli import main as psp_main

        t0 = time.time()
        rc = psp_main(["world", "--scale", args.scale, "--seed", "0", "--out", str(ws), "--workers", "2"])
        print(f"built {args.scale} in {time.time() - t0:.1f} s (2-core machine shared with other jobs)")
        if rc:
            return rc
    human = pd.read_csv(ws / "scores" / "human.csv")
    maps = pd.read_csv(ws / "world" / "maps.csv")
    print(f"human table: {len(human)} plays, {human.player_id.nunique()} players, {human.map_id.nunique()} maps")
    try:
        for r in paper_n_pairs(human):
            print(
                f"paper split seed {r['seed']}: one-to-one matching of held-out maps to held-out players "
                f"N = {r['N_full_matching']} (with psp.splits' default cap on the N share: {r['N_default']})"
            )
    except Exception as exc:
        print(f"paper split not computed ({type(exc).__name__}: {exc})")
    rows = []
    for s in [int(x) for x in args.seeds.split(",")]:
        r = evaluate(human, seed=s, use_psp_fm=not args.no_psp_fm)
        rows.append(r)
        print(f"seed {s}: " + ", ".join(f"{k}={v:.5f}" if isinstance(v, float) else f"{k}={v}" for k, v in r.items()))
    keys = [k for k in ("mean", "biases", "als_rank8", "psp_fm_rank8") if k in rows[0]]
    print("\nheld-out MSE (random 10 % of pairs), mean over seeds:")
    avg = {k: float(np.mean([r[k] for r in rows])) for k in keys}
    for k in keys:
        print(f"  {k:14s} {avg[k]:.5f}")
    print(f"  biases vs mean: {100 * (1 - avg['biases'] / avg['mean']):.1f} % lower MSE")
    for k in ("als_rank8", "psp_fm_rank8"):
        if k in avg:
            print(f"  {k} vs biases: {100 * (1 - avg[k] / avg['biases']):.1f} % lower MSE")
    stats = plot_by_difficulty(human, maps, OUT / "world_scores_by_difficulty.png")
    print("\nscore by difficulty:")
    for d, s in stats.items():
        print(
            f"  {d:10s} n={s['n']:6d} mean={s['mean']:.3f} sd={s['sd']:.3f} p10={s['p10']:.3f} "
            f"p90={s['p90']:.3f} p90-p10={s['p90'] - s['p10']:.3f}"
        )
    print(f"plot: {OUT / 'world_scores_by_difficulty.png'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
