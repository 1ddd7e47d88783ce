"""``psp demo``'s stages are commands the real parser accepts, in the order the data needs them."""

from __future__ import annotations

import argparse

from psp.cli import build_parser
from psp.cli.demo import stages


def _args(**kw):
    base = dict(out="WS", scale="tiny", seed=4, seeds=3, format="html", train_minutes=13.0)
    return argparse.Namespace(**{**base, **kw})


def test_every_stage_parses_and_the_second_k_seed_follows_the_first():
    parser = build_parser()
    argvs = stages(_args())
    parsed = [parser.parse_args([a if a != "{held-out player}" else "p00001" for a in argv]) for argv in argvs]
    k = [p for p in parsed if getattr(p, "synthetic", None) == "K" and p.grid == "N,R"]
    assert [p.seed for p in k] == [4, 5]                   # the averaged second rollout has its own seed
    assert k[0].n_ref == "0,1,5" and k[1].n_ref == "5" and not k[1].trajectories and k[0].trajectories
    commands = [argv[0] for argv in argvs]
    assert commands.index("train-generator") < commands.index("generate") < commands.index("report")


def test_no_player_model_means_no_generate_stage():
    assert "generate" not in [argv[0] for argv in stages(_args(train_minutes=0))]
