"""P: physics-tracked plays (the MuJoCo body tracking K's rollouts or the world's plays, rescored by
TorchSaber) → WS/synthetic/P.csv. The engine is psp.physics_generate (plans ``paper``: the expert panel on
every grid map, and ``pairs``: each grid pair by its own player); this module is P's life as a source: the
request's flags it takes, the rows a fit uses (psp.physics_generate.load_p_rows: pair rows join like K's, the
paper plan's rows are reference rows, the plan tracked from fresh world plays is left out) and the
configurations P enables (P, and KP: own-pair K + the experts' P and K rows)."""

from __future__ import annotations

from generator.errors import TableError
from psp.physics_generate import PhysicsRequest, generate_p, load_p_rows, plan_physics
from psp.sources.base import FitConfig, FitLoad, FitRows, GenerateRequest, Source
from psp.workspace import Workspace

DEFAULT_WORKERS = 2  # P's shards are processes of their own: two at once unless --workers says otherwise


def physics_request(req: GenerateRequest) -> PhysicsRequest:
    """The engine's request of a generate request (the first --n-ref picks the K rows tracked)."""
    return PhysicsRequest(
        origin=req.origin,
        mode=req.physics,
        seed=req.seed,
        shard_size=req.shard_size,
        grid=req.grid,
        workers=req.workers or DEFAULT_WORKERS,
        max_jobs=req.max_jobs,
        n_ref=req.n_ref[0],
        backend=req.backend,
        address=req.address,
    )


def refuse_p(req: GenerateRequest) -> None:
    """The flags of K runs P does not take: a donor's model and the expert panel (P tracks K's own)."""
    if req.generator is not None:
        raise TableError(
            "--generator belongs to --synthetic K: P tracks this workspace's own K rollouts", field="--generator"
        )
    if req.experts:
        raise TableError(
            "--experts belongs to --synthetic K: P tracks the panel K.json records (--from K) or 3 "
            "experts (--from human)",
            field="--experts",
            hint="psp generate --synthetic K --experts 3, then --synthetic P --from K",
        )


def plan_p(ws: Workspace, req: GenerateRequest, split, cache=None, panels=()):
    """P's job table (psp.physics_generate.plan_physics)."""
    return plan_physics(ws, split, physics_request(req))


def generate(ws: Workspace, req: GenerateRequest, progress: bool = True, panels=()) -> dict:
    """Track the plan's plays and write P.csv (psp.physics_generate.generate_p)."""
    return generate_p(ws, physics_request(req), progress)


def load_p(load: FitLoad) -> FitRows:
    """P.csv's rows as fit uses them. A table with only the paper plan's rows tracked from fresh world plays
    is refused when a configuration names P (and left out, with a note, when none does)."""
    p = load_p_rows(load.path, load.n_ref)
    if p.pairs is None and p.references is None and p.left_out:
        why = (
            f"{load.path} holds only the paper plan tracked from fresh world plays (--from human): the world's own "
            f"motion model with the reference players' true traits, the oracle's information, so no fit uses it"
        )
        if load.named:
            raise TableError(
                why,
                file=load.path,
                field="origin",
                hint="psp generate --synthetic K --experts 3, then psp generate --synthetic P --from K",
            )
        load.notes.append(f"note: {why}")
    return FitRows(pairs=p.pairs, references=p.references, meta=p.info())


SOURCE = Source(
    name="P",
    plan=plan_p,
    generate=generate,
    refuse=refuse_p,
    load=load_p,
    configs=(
        FitConfig("P", ("P",), references=("P",), default=True),
        FitConfig("KP", ("K", "P"), references=("K", "P"), default=True),
    ),
)
