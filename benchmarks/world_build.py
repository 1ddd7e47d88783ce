"""World build time, old code against this tree, back to back on the same machine, and whether the files agree.

Each build runs in its own process (imports from one tree only) into a fresh folder, old and new interleaved
``--repeat`` times; the figures are the best wall-clock and CPU seconds of each (CPU: the process and its
workers, so on a shared machine it is the steadier number). Both trees build the same configuration (this tree's
``--scale`` preset, passed field by field, so a preset edited since the old commit does not change the
comparison). Then every file of the last old and new builds is hashed: an optimisation must leave them identical
(the chunk files hold the draws and the TorchSaber outcomes, so identical chunks mean identical scores).

    git worktree add /tmp/old HEAD                    # the code to compare against
    .venv/bin/python benchmarks/world_build.py --old /tmp/old --scale micro
    .venv/bin/python benchmarks/world_build.py --old /tmp/old --scale tiny --max-chunks 3 --repeat 1
    .venv/bin/python benchmarks/world_build.py --old /tmp/old --scale tiny --workers 2 --repeat 1   # the whole world

``--max-chunks`` stops after that many plays chunks (the maps and tables are always built whole).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import subprocess
import sys
import tempfile
from dataclasses import fields
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from generator.world import preset  # noqa: E402  (this tree's presets)
from generator.world.config import WorldConfig  # noqa: E402

DRIVER = r"""
import json, resource, sys, time
sys.path.insert(0, sys.argv[1])
from pathlib import Path
import generator.world.builder as builder
from generator.world.builder import WorldPaths, build_world
from generator.world.config import WorldConfig
from dataclasses import fields
cfg_fields = json.loads(sys.argv[3])
known = {f.name for f in fields(WorldConfig)}
cfg = WorldConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in cfg_fields.items() if k in known})
W = Path(sys.argv[2])
paths = WorldPaths(W / "world/maps", W / "world/plays", W / "world/players.csv", W / "world/maps.csv",
                   W / "scores/human.csv", W / "manifest.json")
max_chunks = None if sys.argv[5] == "none" else int(sys.argv[5])
maps_cpu = []
build_maps = builder.build_maps
def timed_build_maps(*a, **kw):                     # the maps stage's CPU seconds (it runs in this process)
    c = time.process_time()
    try:
        return build_maps(*a, **kw)
    finally:
        maps_cpu.append(time.process_time() - c)
builder.build_maps = timed_build_maps
t0, c0 = time.perf_counter(), time.process_time()
m = build_world(cfg, 0, paths, workers=int(sys.argv[4]), progress=False, max_chunks=max_chunks)
wall = time.perf_counter() - t0
cpu = time.process_time() - c0 + resource.getrusage(resource.RUSAGE_CHILDREN).ru_utime
print(json.dumps({"wall_s": wall, "cpu_s": cpu, "maps_cpu_s": sum(maps_cpu), "plays_cpu_s": cpu - sum(maps_cpu),
                  "unknown_fields": sorted(set(cfg_fields) - known),
                  "chunks": m.get("chunks_done", m.get("counts", {}).get("chunks"))}))
"""


def _build(tree: Path, out: Path, cfg: dict, workers: int, max_chunks: int | None) -> dict:
    res = subprocess.run(
        [
            sys.executable,
            "-c",
            DRIVER,
            str(tree),
            str(out),
            json.dumps(cfg),
            str(workers),
            "none" if max_chunks is None else str(max_chunks),
        ],
        capture_output=True,
        text=True,
        check=False,
        cwd=str(tree),
    )
    if res.returncode != 0:
        raise SystemExit(f"build with {tree} failed:\n{res.stderr[-3000:]}")
    return json.loads(res.stdout.strip().splitlines()[-1])


def _hashes(root: Path) -> dict[str, str]:
    return {
        str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(root.rglob("*"))
        if p.is_file()
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--old", required=True, type=Path, help="a checkout of the code to compare against")
    ap.add_argument("--scale", default="micro", help="world preset of this tree (default micro)")
    ap.add_argument("--max-chunks", type=int, default=None, help="plays chunks to build (default: all)")
    ap.add_argument("--workers", type=int, default=1, help="local worker processes (default 1)")
    ap.add_argument("--repeat", type=int, default=2, help="old/new pairs, interleaved (default 2)")
    ap.add_argument("--json", type=Path, default=None, help="also write the figures here")
    args = ap.parse_args(argv)
    cfg = {f.name: getattr(preset(args.scale), f.name) for f in fields(WorldConfig)}
    runs: dict[str, list[dict]] = {"old": [], "new": []}
    with tempfile.TemporaryDirectory(prefix="world-build-") as tmp:
        for r in range(args.repeat):
            for name, tree in (("old", args.old.resolve()), ("new", REPO)):
                out = Path(tmp) / f"{name}-{r}"
                runs[name].append(_build(tree, out, cfg, args.workers, args.max_chunks))
                print(
                    f"{name} #{r}: {runs[name][-1]['wall_s']:.1f} s wall, {runs[name][-1]['cpu_s']:.1f} s CPU",
                    flush=True,
                )
        last = args.repeat - 1
        old_h, new_h = _hashes(Path(tmp) / f"old-{last}"), _hashes(Path(tmp) / f"new-{last}")
    differ = sorted(k for k in old_h.keys() | new_h.keys() if old_h.get(k) != new_h.get(k))
    best = {
        name: {key: min(r[key] for r in rs) for key in ("wall_s", "cpu_s", "maps_cpu_s", "plays_cpu_s")}
        for name, rs in runs.items()
    }
    out = {
        "scale": args.scale,
        "max_chunks": args.max_chunks,
        "workers": args.workers,
        "repeat": args.repeat,
        "old": best["old"],
        "new": best["new"],
        "speedup_wall": best["old"]["wall_s"] / best["new"]["wall_s"],
        "speedup_cpu": best["old"]["cpu_s"] / best["new"]["cpu_s"],
        "speedup_plays_cpu": best["old"]["plays_cpu_s"] / best["new"]["plays_cpu_s"],
        "files": len(new_h),
        "identical": not differ,
        "differing_files": differ[:20],
        "old_unknown_fields": runs["old"][0]["unknown_fields"],
        "chunks": runs["new"][0]["chunks"],
    }
    print(
        f"{args.scale} world ({'all' if args.max_chunks is None else args.max_chunks} chunks, {args.workers} "
        f"worker(s)): old {best['old']['wall_s']:.1f} s wall / {best['old']['cpu_s']:.1f} s CPU, new "
        f"{best['new']['wall_s']:.1f} s / {best['new']['cpu_s']:.1f} s: {out['speedup_wall']:.2f}× wall, "
        f"{out['speedup_cpu']:.2f}× CPU (plays stage {best['old']['plays_cpu_s']:.1f} → "
        f"{best['new']['plays_cpu_s']:.1f} s CPU: {out['speedup_plays_cpu']:.2f}×); {len(new_h)} files, "
        + ("identical" if not differ else f"{len(differ)} differ: {', '.join(differ[:5])}")
    )
    print(json.dumps(out))
    if args.json:
        args.json.write_text(json.dumps(out, indent=2) + "\n")
    return 0 if not differ else 1


if __name__ == "__main__":
    sys.exit(main())
