"""``psp demo``'s stages are commands the real parser accepts, in the order the data needs them."""

from __future__ import annotations

import argparse

from psp.cli import build_parser
from psp.cli.demo import _label, stages, summary


def _args(**kw):
    base = dict(out="WS", scale="tiny", seed=4, seeds=3, format="html", train_steps=1939, train_minutes=None)
    return argparse.Namespace(**{**base, **kw})


def test_every_stage_parses_and_the_second_k_seed_follows_the_first():
    parser = build_parser()
    argvs = stages(_args())
    parsed = [parser.parse_args([a if a != "{held-out player}" else "p00001" for a in argv]) for argv in argvs]
    k = [p for p in parsed if getattr(p, "synthetic", None) == "K" and p.grid == "N,R"]
    assert [p.seed for p in k] == [4, 5]  # the averaged second rollout has its own seed
    assert k[0].n_ref == "0,1,5" and k[1].n_ref == "5" and not k[1].trajectories and k[0].trajectories
    commands = [argv[0] for argv in argvs]
    assert commands.index("train-generator") < commands.index("generate") < commands.index("report")


def test_no_player_model_means_no_generate_stage():
    assert "generate" not in [argv[0] for argv in stages(_args(train_steps=0))]
    assert "generate" not in [argv[0] for argv in stages(_args(train_minutes=0))]


def test_the_player_model_trains_a_fixed_number_of_steps_unless_minutes_are_given():
    train = {tuple(argv[:1]): argv for argv in stages(_args())}[("train-generator",)]
    assert train[-2:] == ["--steps", "1939"]
    parsed = build_parser().parse_args(["demo", "--train-minutes", "5"])
    assert parsed.train_minutes == 5.0
    train = [argv for argv in stages(parsed) if argv[0] == "train-generator"][0]
    assert train[-2:] == ["--minutes", "5.0"]


def test_the_summary_lists_each_stage_and_the_total():
    text = summary(
        [
            (_label(["world", "--scale", "tiny", "--out", "WS"]), 60.0),
            (_label(["fit", "--workspace", "WS", "--seed", "0"]), 30.5),
        ]
    )
    lines = text.splitlines()
    assert lines[1].split() == ["60.0", "s", "psp", "world", "--scale", "tiny"]
    assert lines[2].split() == ["30.5", "s", "psp", "fit", "--seed", "0"]
    assert lines[3].split()[:2] == ["90.5", "s"] and "(1.5 min)" in lines[3]
