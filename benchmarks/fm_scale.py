"""The FM at leaderboard scale: ``psp fit --scores T --split pairs --test-fraction 0.1`` on a 1 M-play table,
where the time goes, and myFM on the same split in the same run.

The table (:func:`scale_table`) is world-like: players play unevenly (a Pareto tail of activity, as on real
leaderboards and in ``psp.tables.leaderboard_table``), maps are unevenly popular (a Pareto tail too), and a
play scores truth + noise with truth = base + player bias + map bias + a rank-4 player × map interaction
(clipped to [0, 1]); a ``truth`` column gives the noise floor. The default is 100 k players × 10 k maps ×
1 M plays; ``--plays 100000 --players 10000 --maps 1000`` is the development size.

What runs: the fit's library call (``psp.fitting.fit`` with the request ``psp fit`` builds from the command
above), under cProfile when ``--profile`` is given (the top entries by cumulative time are printed, grouped
into FM sweeps, pilot chain, recommender, baselines and writing; cProfile sees the main thread only, so the
chains in other threads, psp.fm_bayes — below leaderboard scale the final chain beside the pilot, at it the
second chain — show as the main thread's chain plus its wait), then,
with ``--baseline DIR``, the same fit by the psp of another checkout (e.g. ``git worktree add /tmp/fm_old HEAD``)
in a fresh process on the same table and split, then myFM rank 10 with 100 sweeps and myFM rank 10 with its
sweeps set so that its CPU time equals our whole fit's (the equal-budget comparison: wall time on a shared
machine varies with the load, CPU time less), all on the same split. Peak RSS is the process's
(``resource.getrusage``; it includes the table this script holds, which the ``--baseline`` process does not);
the fit runs first, so the peak printed after it is the fit's. Prints wall and CPU time, peak RSS and MSE of
each, and where the fit's main thread spent its wall time (Linux schedstat): on a CPU, waiting for one (the
machine's load, the fit's other threads included) or neither (blocked: IO, a lock, a thread join).

Usage:
    .venv/bin/python benchmarks/fm_scale.py                                      # 1 M plays
    .venv/bin/python benchmarks/fm_scale.py --plays 100000 --players 10000 --maps 1000 --profile
    .venv/bin/python benchmarks/fm_scale.py --args "--seeds 5 --recommender-seeds 3"   # extra psp fit flags
    .venv/bin/python benchmarks/fm_scale.py --baseline /tmp/fm_old                      # old code, same run
"""

from __future__ import annotations

import argparse
import contextlib
import cProfile
import io
import json
import os
import pstats
import resource
import shlex
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.append(str(Path(__file__).resolve().parent))  # after the repo: benchmarks/generator.py is no package

from fm_peers import _import_myfm  # noqa: E402

from psp.cli import main as psp_main  # noqa: E402


def scale_table(
    n_players: int = 100_000,
    n_maps: int = 10_000,
    n_plays: int = 1_000_000,
    base: float = 0.7,
    player_sd: float = 0.08,
    map_sd: float = 0.08,
    interaction: float = 0.3,
    rank: int = 4,
    noise: float = 0.06,
    seed: int = 0,
) -> pd.DataFrame:
    """``n_plays`` distinct (player, map) plays of a world-like leaderboard (see the module docstring)."""
    rng = np.random.default_rng(seed)
    u = rng.normal(0, 0.3, (n_players, rank)) / np.sqrt(rank / 4)
    v = rng.normal(0, 0.3, (n_maps, rank)) / np.sqrt(rank / 4)
    bp, bm = rng.normal(0, player_sd, n_players), rng.normal(0, map_sd, n_maps)
    activity = rng.pareto(1.5, n_players) + 0.2
    popularity = rng.pareto(1.2, n_maps) + 0.2
    codes = np.zeros(0, np.int64)
    while len(codes) < n_plays:  # draw plays by activity × popularity until n_plays distinct pairs
        need = int((n_plays - len(codes)) * 1.2) + 1000
        pi = rng.choice(n_players, need, p=activity / activity.sum())
        mi = rng.choice(n_maps, need, p=popularity / popularity.sum())
        codes = np.unique(np.concatenate([codes, pi.astype(np.int64) * n_maps + mi]))
    codes = rng.permutation(codes)[:n_plays]
    pi, mi = codes // n_maps, codes % n_maps
    truth = np.clip(base + bp[pi] + bm[mi] + interaction * (u[pi] * v[mi]).sum(1), 0, 1)
    score = np.clip(truth + rng.normal(0, noise, n_plays), 0, 1)
    return pd.DataFrame(
        dict(
            player_id=np.char.add("p", pi.astype(str)),
            map_id=np.char.add("m", mi.astype(str)),
            score=score,
            truth=truth,
        )
    )


def peak_rss_mib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def thread_sched() -> tuple[float, float] | None:
    """(seconds on a CPU, seconds waiting in the run queue) of this thread so far, from Linux's schedstat; None
    elsewhere. Wall time minus both is time blocked (IO, a lock, a join): it tells waiting from load."""
    try:
        on_cpu, queued = Path("/proc/thread-self/schedstat").read_text().split()[:2]
    except OSError:
        return None
    return int(on_cpu) / 1e9, int(queued) / 1e9


GROUPS = (
    ("FM Gibbs sweeps (final chains)", "_sample"),
    ("pilot chains", "_tune_sweeps"),
    ("recommender", "fit_recommender"),
    ("baselines", "baselines.py"),
    ("FM predict", "predict_dist"),
    ("model save", "save"),
    ("CSV writing", "to_csv"),
    ("CSV reading", "read_csv"),
    ("split", "pairs_split"),
)


def _profile_summary(prof: cProfile.Profile, top: int) -> None:
    stats = pstats.Stats(prof)
    print("\nwhere the time goes (cumulative seconds; groups overlap where one calls another):")
    for label, needle in GROUPS:
        cum = sum(v[3] for k, v in stats.stats.items() if needle in k[2] or needle in k[0] and k[2] == "fit")
        print(f"  {label:<32} {cum:8.1f} s")
    out = io.StringIO()
    pstats.Stats(prof, stream=out).sort_stats("cumulative").print_stats(top)
    print(out.getvalue()[-6000:])


def fit_argv(table_csv: Path, out: Path, extra: list[str]) -> list[str]:
    """``fit --scores T --split pairs --test-fraction 0.1 --out OUT --quiet [extra]``."""
    split = ["--split", "pairs", "--test-fraction", "0.1"]
    return ["fit", "--scores", str(table_csv), *split, "--out", str(out), "--quiet", *extra]


def run_fit(table_csv: Path, out: Path, extra: list[str], profile: bool, top: int) -> dict:
    """``psp fit`` (:func:`fit_argv`) in this process; wall and CPU time, the main thread's run-queue wait,
    peak RSS and the metrics."""
    prof = cProfile.Profile() if profile else None
    s0, t0, c0 = thread_sched(), time.perf_counter(), time.process_time()
    if prof:
        prof.enable()
    rc = psp_main(fit_argv(table_csv, out, extra))
    if prof:
        prof.disable()
    secs, cpu, s1 = time.perf_counter() - t0, time.process_time() - c0, thread_sched()
    if rc != 0:
        raise SystemExit(f"psp fit failed (exit {rc})")
    if prof:
        _profile_summary(prof, top)
    metrics = json.loads((out / "metrics.json").read_text())
    sched = None if s0 is None or s1 is None else dict(on_cpu=s1[0] - s0[0], queued=s1[1] - s0[1])
    return dict(seconds=secs, cpu_seconds=cpu, peak_rss_mib=peak_rss_mib(), metrics=metrics, main_thread=sched)


def run_baseline_fit(tree: Path, table_csv: Path, out: Path, extra: list[str]) -> dict:
    """The same ``psp fit`` by the psp of checkout ``tree``, in a fresh process (its own imports); wall and CPU
    time of the fit call as :func:`run_fit` times it (imports left out), the process's peak RSS and the metrics.
    The peak is the child's own VmHWM: its ``getrusage`` maximum starts at this process's size (the fork)."""
    timing = out.with_name(out.name + ".time.json")
    code = (
        f"import json, re, sys, time; sys.path.insert(0, {str(tree)!r}); from psp.cli import main; "
        f"t0, c0 = time.perf_counter(), time.process_time(); rc = main({fit_argv(table_csv, out, extra)!r}); "
        f"secs, cpu = time.perf_counter() - t0, time.process_time() - c0; "
        f"hwm = int(re.search(r'VmHWM:\\s+(\\d+)', open('/proc/self/status').read()).group(1)) / 1024; "
        f"open({str(timing)!r}, 'w').write(json.dumps([secs, cpu, hwm])); sys.exit(rc)"
    )
    subprocess.run([sys.executable, "-c", code], check=True)
    secs, cpu, rss = json.loads(timing.read_text())
    metrics = json.loads((out / "metrics.json").read_text())
    return dict(seconds=secs, cpu_seconds=cpu, peak_rss_mib=rss, metrics=metrics)


def _print_fit(name: str, fit: dict) -> None:
    """One fit's wall, CPU, peak RSS and per-model metrics."""
    print(
        f"\n{name}: {fit['seconds']:.1f} s wall, {fit['cpu_seconds']:.1f} s CPU (all threads), "
        f"peak RSS {fit['peak_rss_mib']:.0f} MiB"
    )
    if fit.get("main_thread"):
        on, queued = fit["main_thread"]["on_cpu"], fit["main_thread"]["queued"]
        print(
            f"  main thread: {on:.1f} s on a CPU, {queued:.1f} s waiting for one (load, its own threads included), "
            f"{fit['seconds'] - on - queued:.1f} s blocked (IO, locks, joins)"
        )
    for name, c in fit["metrics"]["configs"].items():
        r = c["r"] if c["r"] is None else round(c["r"], 4)
        print(
            f"  {name:<8} MSE {c['mse']:.4e} ± {c['mse_se']:.1e}  r {r}  fit {c['fit_seconds']:.1f} s"
            + (f"  sweeps {c['n_epochs']}" if "n_epochs" in c else "")
        )


def run_myfm(train: pd.DataFrame, test: pd.DataFrame, rank: int, n_iter: int, seed: int = 0) -> dict:
    """myFM (rank, n_iter sweeps, the first fifth burn-in) on the same split; time includes the one-hot encoding."""
    myfm = _import_myfm()
    from sklearn.preprocessing import OneHotEncoder

    t0, c0 = time.perf_counter(), time.process_time()
    enc = OneHotEncoder(handle_unknown="ignore")
    Xtr = enc.fit_transform(train[["player_id", "map_id"]])
    model = myfm.MyFMRegressor(rank=rank, random_seed=seed)
    with contextlib.redirect_stderr(io.StringIO()):
        model.fit(Xtr, train["score"].to_numpy(), n_iter=n_iter, n_kept_samples=n_iter - n_iter // 5)
    pred = np.clip(model.predict(enc.transform(test[["player_id", "map_id"]])), 0, 1)
    secs, cpu = time.perf_counter() - t0, time.process_time() - c0
    mse = float(np.mean((pred - test["score"].to_numpy()) ** 2))
    return dict(seconds=secs, cpu_seconds=cpu, mse=mse, n_iter=n_iter)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--players", type=int, default=100_000)
    ap.add_argument("--maps", type=int, default=10_000)
    ap.add_argument("--plays", type=int, default=1_000_000)
    ap.add_argument("--table-seed", type=int, default=0)
    ap.add_argument("--args", default="", help="extra psp fit arguments (quoted)")
    ap.add_argument("--profile", action="store_true", help="profile the fit with cProfile")
    ap.add_argument("--top", type=int, default=25, help="profile entries printed")
    ap.add_argument("--no-myfm", action="store_true")
    ap.add_argument("--myfm-iters", type=int, default=100)
    ap.add_argument("--no-equal-time", action="store_true", help="skip myFM at our fit's wall time")
    ap.add_argument("--keep", type=Path, default=None, help="write the table and fit here instead of a temp folder")
    ap.add_argument("--baseline", type=Path, default=None, help="also fit with the psp of this checkout (old code)")
    args = ap.parse_args(argv)
    print(f"machine: {os.cpu_count()} CPU cores; load average {os.getloadavg()[0]:.2f} (shared machine)")
    t0 = time.perf_counter()
    table = scale_table(args.players, args.maps, args.plays, seed=args.table_seed)
    plays = table.player_id.value_counts()
    print(
        f"table: {len(table)} plays, {table.player_id.nunique()} players (median {plays.median():.0f} plays, "
        f"{(plays <= 2).mean():.0%} with <= 2), {table.map_id.nunique()} maps, score sd {table.score.std():.3f}; "
        f"made in {time.perf_counter() - t0:.1f} s"
    )
    with tempfile.TemporaryDirectory(prefix="fm_scale.") as tmp:
        root = args.keep or Path(tmp)
        root.mkdir(parents=True, exist_ok=True)
        csv = root / "table.csv"
        table.drop(columns="truth").to_csv(csv, index=False)
        fit = run_fit(csv, root / "fit", shlex.split(args.args), args.profile, args.top)
        _print_fit("psp fit", fit)
        if args.baseline is not None:
            old = run_baseline_fit(args.baseline.resolve(), csv, root / "baseline", shlex.split(args.args))
            _print_fit(f"psp fit of {args.baseline}", old)
            same = (root / "fit/split/test.csv").read_bytes() == (root / "baseline/split/test.csv").read_bytes()
            print(f"  same test pairs: {same}")
        test = pd.read_csv(root / "fit" / "split" / "test.csv", dtype={"player_id": str, "map_id": str})
        train = pd.read_csv(root / "fit" / "split" / "train.csv", dtype={"player_id": str, "map_id": str})
        truth = test.merge(table[["player_id", "map_id", "truth"]], on=["player_id", "map_id"])
        print(f"  noise floor MSE {float(((truth.score - truth.truth) ** 2).mean()):.4e}")
        if not args.no_myfm:
            a = run_myfm(train, test, 10, args.myfm_iters)
            print(
                f"myFM rank 10, {a['n_iter']} sweeps: {a['seconds']:.1f} s wall, {a['cpu_seconds']:.1f} s CPU, "
                f"MSE {a['mse']:.4e}"
            )
            if not args.no_equal_time:  # myFM given our whole fit's CPU time (wall time under load varies)
                n_eq = max(5, int(round(fit["cpu_seconds"] / (a["cpu_seconds"] / a["n_iter"]))))
                b = run_myfm(train, test, 10, n_eq)
                print(
                    f"myFM rank 10, our fit's CPU time ({n_eq} sweeps): {b['seconds']:.1f} s wall, "
                    f"{b['cpu_seconds']:.1f} s CPU, MSE {b['mse']:.4e}"
                )
        print(f"peak RSS of the whole run {peak_rss_mib():.0f} MiB; load average {os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
