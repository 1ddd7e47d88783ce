"""Scale-out throughput: ``psp world`` on the local pool vs Ray (1 and 2 workers), and player-model training
with torchrun (1 and 2 processes, Gloo on CPU).

World: the same world (micro preset with more songs and players, ``--songs/--players``) built from scratch by
each backend into its own folder (after an untimed warm-up build); the files are checked equal; plays/s is
plays ÷ the build's wall time, which includes the driver's serial stages (maps, play matrix, human.csv).
Ray's instance is started before the clock starts (its start-up, ≈ 6–9 s here, is printed apart): a cluster
is started once and serves many builds.

Generate and fit: ``psp generate --synthetic K`` and ``--synthetic oracle`` on the training workspace (the
model of the last training run) or ``--generate WS``, and ``psp fit`` on a planted table, each by the local
pool and Ray with 1 and 2 workers; rows/s (runs/s) is the output over the command's wall time, which includes
its serial stages (loading the model, merging); the outputs are checked equal.

Training: ``psp train-generator --preset P --steps S`` under ``torchrun --standalone --nproc-per-node N``,
one thread per process; steps/s from the run's own training seconds (curve.csv), so start-up and the
keyframe cache are left out; the world is the world rows' one (``--songs``, ``--players``), so that it has a
paper split for the generate rows. ``same global batch``: the preset's batch split over the ranks (strong
scaling); ``batch × N``: each rank keeps the preset's batch (weak scaling: samples/s is the figure).

    .venv/bin/python benchmarks/scale.py [--songs 48 --players 400 --preset micro --steps 60]
    .venv/bin/python benchmarks/scale.py --skip-world --skip-train --generate WS [--jobs 48 --shard-size 12]
    .venv/bin/python benchmarks/scale.py --skip-world --skip-train --skip-generate --skip-oracle   # fit only
"""

from __future__ import annotations

import argparse
import csv
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))


def paths_in(root: Path):
    from generator.world import WorldPaths

    return WorldPaths(
        root / "world" / "maps",
        root / "world" / "plays",
        root / "world" / "players.csv",
        root / "world" / "maps.csv",
        root / "scores" / "human.csv",
        root / "manifest.json",
    )


def tree_bytes(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def build(cfg, root: Path, backend) -> tuple[float, int]:
    from generator.world import build_world

    t0 = time.perf_counter()
    man = build_world(cfg, 0, paths_in(root), progress=False, backend=backend)
    return time.perf_counter() - t0, int(man["counts"]["plays"])


def world_rows(args, tmp: Path) -> list[tuple]:
    import ray

    from generator.executor import Backend
    from generator.world import preset

    cfg = preset("micro", n_songs=args.songs, n_players=args.players, maps_per_chunk=args.maps_per_chunk)
    build(preset("micro"), tmp / "warm-up", Backend())  # one-off imports and first-call costs, untimed
    rows, ref = [], None
    # every backend runs a job with one torch thread (generator.executor.one_torch_thread), in process too
    for kind, workers, threads in (("local", 1, 1), ("local", 2, 1), ("ray", 1, 1), ("ray", 2, 1)):
        root = tmp / f"world-{kind}-{workers}"
        started = 0.0
        if kind == "ray":
            t0 = time.perf_counter()
            ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False)
            started = time.perf_counter() - t0
        try:
            secs, plays = build(cfg, root, Backend(kind, workers=workers))
        finally:
            if kind == "ray":
                ray.shutdown()
        files = tree_bytes(root)
        ref = ref or files
        rows.append((kind, workers, threads, secs, plays, plays / secs, started, files == ref))
        shutil.rmtree(root)
    return rows


def train_rate(ws: Path, ranks: int, batch: int, args) -> tuple[float, float]:
    """(steps/s, samples/s) of a fresh run of ``args.steps`` steps on ``ranks`` processes."""
    shutil.rmtree(ws / "generator", ignore_errors=True)
    psp = [
        "-m",
        "psp",
        "train-generator",
        "--workspace",
        str(ws),
        "--preset",
        args.preset,
        "--steps",
        str(args.steps),
        "--batch",
        str(batch),
        "--quiet",
    ]
    cmd = (
        [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc-per-node", str(ranks)]
        + psp
        + ["--distributed"]
    )
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    res = subprocess.run(cmd, cwd=REPO, env=env, capture_output=True, text=True)
    if res.returncode:
        raise SystemExit(res.stderr[-2000:])
    with open(ws / "generator" / "curve.csv") as f:
        last = list(csv.DictReader(f))[-1]
    secs = float(last["seconds"])
    return int(last["step"]) / secs, int(last["samples"]) / secs


def train_rows(args, tmp: Path) -> list[tuple]:
    from generator.executor import Backend
    from generator.model.config import preset
    from generator.world import build_world
    from generator.world import preset as world_preset
    from psp.workspace import Workspace

    ws = tmp / "train-ws"  # the world of the world rows: big enough for a paper split, so K can run on it
    cfg = world_preset("micro", n_songs=args.songs, n_players=args.players, maps_per_chunk=args.maps_per_chunk)
    build_world(cfg, 0, Workspace.at(ws).world_paths(), progress=False, backend=Backend(workers=2))
    batch = preset(args.preset)[1].batch
    rows = []
    for label, ranks, b in (
        ("1 process", 1, batch),
        ("2 ranks, same global batch", 2, batch),
        ("2 ranks, batch × 2", 2, 2 * batch),
    ):
        rows.append((label, ranks, b, *train_rate(ws, ranks, b, args)))
    return rows


RUNS = (("local", 1), ("local", 2), ("ray", 1), ("ray", 2))


def timed_cli(kind: str, workers: int, argv: list[str]) -> tuple[float, float]:
    """(seconds of the psp command, Ray start-up seconds) for ``psp argv --backend kind --workers workers``;
    Ray's instance is started before the clock starts and shut down after."""
    from psp.cli import main as psp

    started = 0.0
    if kind == "ray":
        import ray

        t0 = time.perf_counter()
        ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False)
        started = time.perf_counter() - t0
    t0 = time.perf_counter()
    try:
        assert psp([*argv, "--backend", kind, "--workers", str(workers)]) == 0
    finally:
        secs = time.perf_counter() - t0
        if kind == "ray":
            import ray

            ray.shutdown()
    return secs, started


def linked_workspace(src: Path, ws: Path) -> Path:
    """A workspace of links to ``src``'s read-only parts and a fresh synthetic/ folder."""
    ws.mkdir()
    for part in ("manifest.json", "world", "scores", "splits", "generator"):
        if (src / part).exists():
            (ws / part).symlink_to((src / part).resolve())
    return ws


def generate_rows(args, tmp: Path, src: Path, source: str) -> list[tuple]:
    """``psp generate --synthetic K`` (the first ``--jobs`` jobs of the N grid) or ``--synthetic oracle`` (every
    grid pair) on a trained workspace, by each backend into a fresh synthetic/ folder; rows compared."""
    import pandas as pd

    if source == "K":
        extra = ["--grid", "N", "--max-jobs", str(args.jobs), "--shard-size", str(args.shard_size), "--no-trajectories"]
    else:
        extra = ["--shard-size", str(args.oracle_shard_size)]
    if source == "K":  # one-off imports and first-call costs, untimed
        timed_cli(
            "local",
            1,
            [
                "generate",
                "--workspace",
                str(linked_workspace(src, tmp / "K-warm-up")),
                "--grid",
                "N",
                "--max-jobs",
                "1",
                "--n-traj",
                "2",
                "--quiet",
            ],
        )
    rows, ref = [], None
    for kind, workers in RUNS:
        ws = linked_workspace(src, tmp / f"{source}-{kind}-{workers}")
        secs, started = timed_cli(
            kind, workers, ["generate", "--workspace", str(ws), "--synthetic", source, *extra, "--quiet"]
        )
        k = pd.read_csv(ws / "synthetic" / f"{source}.csv").sort_values(["player_id", "map_id"]).reset_index(drop=True)
        ref = k if ref is None else ref
        same = bool(len(k) == len(ref) and (k["score"].to_numpy() == ref["score"].to_numpy()).all())
        rows.append((kind, workers, secs, len(k), len(k) / secs, started, same))
    return rows


def fit_rows(args, tmp: Path) -> list[tuple]:
    """``psp fit`` (Bayesian FM, configs none and K, ``--fit-seeds`` seeds) on a planted workspace, each
    backend into its own --out; predictions.csv compared byte for byte."""
    from psp.tables import planted_tables

    ws = tmp / "fit-ws"
    (ws / "scores").mkdir(parents=True)
    (ws / "synthetic").mkdir()
    human, synthetic = planted_tables(n_players=args.fit_players, n_maps=args.fit_players // 2, density=0.3, seed=0)
    human.frame.drop(columns="truth").to_csv(ws / "scores" / "human.csv", index=False)
    s = synthetic.frame.drop(columns="truth")
    s[s.source == "K"].to_csv(ws / "synthetic" / "K.csv", index=False)
    argv = ["fit", "--workspace", str(ws), "--synthetic", "K", "--recommender-seeds", "0", "--quiet"]
    timed_cli("local", 1, [*argv, "--seeds", "1", "--out", str(tmp / "fit-warm-up")])  # first-call costs, untimed
    argv += ["--seeds", str(args.fit_seeds), "--iters", str(args.fit_iters)]
    rows, ref = [], None
    for kind, workers in RUNS:
        out = tmp / f"fit-{kind}-{workers}"
        secs, started = timed_cli(kind, workers, [*argv, "--out", str(out)])
        pred = (out / "predictions.csv").read_bytes()
        ref = pred if ref is None else ref
        runs = 2 * args.fit_seeds
        rows.append((kind, workers, secs, runs, runs / secs, started, pred == ref))
    return rows


def print_rows(title: str, unit: str, rows: list[tuple]) -> None:
    print(f"\n{title}")
    print(f"| backend | workers | s | {unit} | {unit}/s | vs local 1 | Ray start-up s | output equal |")
    print("|---|---|---|---|---|---|---|---|")
    for kind, w, secs, n, rate, started, same in rows:
        print(f"| {kind} | {w} | {secs:.1f} | {n} | {rate:.2f} | {rate / rows[0][4]:.2f} | {started:.1f} | {same} |")
    print(f"ray 2 / ray 1: {rows[3][4] / rows[2][4]:.2f}×; local 2 / local 1: {rows[1][4] / rows[0][4]:.2f}×")


def main() -> None:
    args = _parser().parse_args()
    print(f"load average before: {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    with tempfile.TemporaryDirectory(prefix="psp-scale-") as d:
        tmp = Path(d)
        if not args.skip_world:
            _print_world(args, world_rows(args, tmp))
        if not args.skip_train:
            _print_train(args, train_rows(args, tmp))
        src = args.generate or (None if args.skip_train else tmp / "train-ws")  # the last training run's model
        if src is not None and not args.skip_generate:
            print_rows(
                f"psp generate --synthetic K, {args.jobs} N jobs in shards of {args.shard_size}, model of "
                f"{args.generate or 'the last training run above'}",
                "rows",
                generate_rows(args, tmp, src, "K"),
            )
        if src is not None and not args.skip_oracle:
            print_rows(
                f"psp generate --synthetic oracle, every grid pair, shards of >= {args.oracle_shard_size} pairs",
                "rows",
                generate_rows(args, tmp, src, "oracle"),
            )
        if not args.skip_fit:
            print_rows(
                f"psp fit (bayes, {args.fit_iters} sweeps, configs none and K, {args.fit_seeds} seeds, planted "
                f"{args.fit_players} players)",
                "runs",
                fit_rows(args, tmp),
            )
    print(f"load average after: {os.getloadavg()[0]:.2f}")


def _parser() -> argparse.ArgumentParser:
    """The benchmark's options: the world's size, the training run, and which steps run."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--songs", type=int, default=48)
    ap.add_argument("--players", type=int, default=400)
    ap.add_argument("--maps-per-chunk", type=int, default=2)
    ap.add_argument("--preset", default="micro", choices=("micro", "cpu"))
    ap.add_argument("--steps", type=int, default=60)
    ap.add_argument("--skip-world", action="store_true")
    ap.add_argument("--skip-train", action="store_true")
    ap.add_argument(
        "--generate",
        type=Path,
        default=None,
        help="time psp generate on this trained workspace (its files are only read); default: the "
        "workspace of the training rows, with the model of the last of them",
    )
    ap.add_argument("--jobs", type=int, default=48, help="K: jobs of the N grid per backend")
    ap.add_argument("--shard-size", type=int, default=12, help="K: jobs per shard (one task each)")
    ap.add_argument("--oracle-shard-size", type=int, default=8, help="oracle: at least this many pairs per shard")
    ap.add_argument("--skip-generate", action="store_true", help="no K rows")
    ap.add_argument("--skip-oracle", action="store_true", help="no oracle rows")
    ap.add_argument("--skip-fit", action="store_true", help="no psp fit rows")
    ap.add_argument("--fit-seeds", type=int, default=4, help="psp fit: seeds per configuration")
    ap.add_argument("--fit-players", type=int, default=1000, help="psp fit: players of the planted table")
    ap.add_argument("--fit-iters", type=int, default=400, help="psp fit: Gibbs sweeps per run")
    return ap


def _print_world(args, rows: list[tuple]) -> None:
    """psp world's table: build time and plays per second per backend and worker count."""
    base = rows[0][5]
    print(
        f"\npsp world, micro preset with {args.songs} songs, {args.players} players, "
        f"{args.maps_per_chunk} maps per chunk"
    )
    print(
        "| backend | workers | torch threads each | build s | plays | plays/s | vs local 1 (1 thread) "
        "| Ray start-up s | files equal |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for kind, w, th, secs, plays, rate, started, same in rows:
        print(
            f"| {kind} | {w} | {th} | {secs:.2f} | {plays} | {rate:.1f} | {rate / base:.2f} | {started:.1f} | {same} |"
        )
    print(
        f"ray 2 workers / ray 1 worker: {rows[3][5] / rows[2][5]:.2f}×; "
        f"local 2 / local 1: {rows[1][5] / rows[0][5]:.2f}×"
    )


def _print_train(args, rows: list[tuple]) -> None:
    """psp train-generator's table under torchrun: steps and samples per second per rank count."""
    base = rows[0][3]
    print(f"\npsp train-generator --preset {args.preset} --steps {args.steps} under torchrun (Gloo, CPU)")
    print("| run | ranks | global batch | steps/s | samples/s | steps/s vs 1 | samples/s vs 1 |")
    print("|---|---|---|---|---|---|---|")
    for label, ranks, b, sps, smp in rows:
        print(f"| {label} | {ranks} | {b} | {sps:.2f} | {smp:.1f} | {sps / base:.2f} | {smp / rows[0][4]:.2f} |")


if __name__ == "__main__":
    main()
