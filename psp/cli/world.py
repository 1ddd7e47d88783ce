"""``psp world``: build the synthetic Beat Saber world into a workspace."""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

from generator.errors import WorldError
from generator.executor import Backend
from generator.world import build_world, preset
from generator.world.players import ELITE_SKILL_TAIL
from psp import __version__
from psp.workspace import Workspace

DEFAULT_WORKERS = max(1, min(8, os.cpu_count() or 1))

EPILOG = """examples:
  psp world --scale tiny --seed 0 --out WS            4.2 k map difficulties, 4 k players, 113 k plays
                                                     (≈ 4–5 min on 2 CPU cores)
  psp world --scale small --seed 1 --out WS --workers 8
  psp world --scale tiny --seed 1 --out DONOR --skill-tail 2   a world whose strongest players reach real
                                                     leaderboards' top (a donor for real leaderboards)
  psp world --scale paper --seed 0 --out WS --workers 16 --device cuda
  psp world --scale paper --seed 0 --out WS --backend ray --address HEAD:6379   on a Ray cluster
                                                     (docs/SCALE.md; needs pip install 'psp[ray]')

writes WS/world/maps/<song>/ (Info.dat + one file per difficulty; map_id = <song>-<difficulty>),
WS/world/plays/chunk-*.npz, WS/world/players.csv, WS/world/maps.csv, WS/scores/human.csv and
WS/manifest.json. Rerunning the same command continues an interrupted build; the result is the
same, file for file, as an uninterrupted one.
"""


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "world",
        help="build the synthetic world (maps, players, plays, human scores)",
        description="Build a synthetic Beat Saber world: procedural maps, simulated players and their "
        "plays, scored by TorchSaber.",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "--scale",
        default="tiny",
        choices=("micro", "tiny", "small", "paper"),
        help="world size preset (micro: a few seconds, for tests)",
    )
    p.add_argument("--seed", type=int, default=0, help="random seed (same seed → same files)")
    p.add_argument("--out", required=True, help="workspace folder")
    p.add_argument(
        "--workers",
        type=int,
        default=DEFAULT_WORKERS,
        help=f"worker processes for the plays (default: this machine's cores, at most 8: {DEFAULT_WORKERS})",
    )
    p.add_argument("--device", default="cpu", help="TorchSaber device (cpu, cuda; with ray, one GPU per task)")
    p.add_argument(
        "--backend",
        default="local",
        choices=("local", "ray"),
        help="where the chunks run: local processes (default) or Ray tasks (same files either way)",
    )
    p.add_argument(
        "--address",
        default=None,
        help="a running Ray cluster (host:port, ray://host:port or auto); without it --backend ray "
        "starts a local Ray instance with --workers CPUs",
    )
    p.add_argument(
        "--skill-tail",
        type=float,
        default=0.0,
        help="stretch the general skill's upper tail (the top 2.3 %% of players); 0 (default) is the world as "
        f"always, {ELITE_SKILL_TAIL:g} brings the strongest to real leaderboards' top on real ranked maps; "
        "another value is another world",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.set_defaults(func=run)


def run(args) -> int:
    if args.workers < 1:
        raise WorldError(f"expected --workers >= 1, got {args.workers}", field="--workers")
    backend = Backend(
        args.backend,
        workers=args.workers,
        address=args.address,
        gpus_per_job=1.0 if args.device.startswith("cuda") else 0.0,
    ).validate()
    ws = Workspace.at(args.out)
    paths = ws.world_paths()
    import numpy
    import torch

    versions = {"psp": __version__, "numpy": numpy.__version__, "torch": torch.__version__.split("+")[0]}
    t0 = time.time()
    manifest = build_world(
        preset(args.scale, skill_tail=args.skill_tail),
        args.seed,
        paths,
        workers=args.workers,
        progress=not args.quiet,
        device=args.device,
        versions=versions,
        backend=backend,
    )
    c = manifest.get("counts", {})
    print(
        f"world {args.scale} seed {args.seed}: {c.get('maps')} maps ({c.get('songs')} songs), "
        f"{c.get('players')} players, {c.get('plays')} plays in {time.time() - t0:.1f} s → {ws.root}",
        file=sys.stderr,
    )
    print(json.dumps({"manifest": str(ws.manifest), "counts": c}))
    return 0
