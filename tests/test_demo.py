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


def test_the_report_stage_answers_style_and_the_shortcut_and_best_rows_cover_n_ref_0_1_5():
    parser = build_parser()
    parsed = [parser.parse_args([a if a != "{held-out player}" else "p1" for a in argv]) for argv in stages(_args())]
    report = [p for p in parsed if p.func.__module__.endswith("report")][-1]
    assert report.style and report.skill_ranks and report.traces
    best = {
        r
        for p in parsed
        if getattr(p, "synthetic", None) == "K" and "best" in p.selection.split(",") and p.grid == "N,R"
        for r in p.n_ref.split(",")
    }
    assert best == {"0", "1", "5"}  # Q3 by rule compares N_ref 5 with 0 at the paper's rule, within R's maps
    assert not any(getattr(p, "synthetic", None) == "P" for p in parsed)
    assert any("paper" in str(getattr(p, "elite", "") or "") for p in parsed)  # Q1 by the paper's protocol


def test_physics_adds_q5_tracking_q6_sweep_and_a_fit_at_the_papers_rule():
    parser = build_parser()
    argvs = stages(_args(physics=True))
    parsed = [parser.parse_args([a if a != "{held-out player}" else "p1" for a in argv]) for argv in argvs]
    order = [(p.synthetic if hasattr(p, "synthetic") else None, argv[0]) for p, argv in zip(parsed, argvs)]
    experts = next(i for i, p in enumerate(parsed) if getattr(p, "experts", 0) == 3)
    tracked = next(i for i, p in enumerate(parsed) if getattr(p, "synthetic", None) == "P")
    assert experts < tracked and parsed[tracked].origin == "K", order
    fits = [p for p, argv in zip(parsed, argvs) if argv[0] == "fit" and p.synthetic]
    assert any(p.sweep and set(p.synthetic.split(",")) >= {"K", "P", "KP"} for p in fits)
    assert any(p.selection == "best" and str(p.out).endswith("fit-best") for p in fits)
    assert any(getattr(p, "agents_per_map", 0) == 8 for p in parsed)
