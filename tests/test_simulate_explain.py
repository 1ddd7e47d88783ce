"""``psp simulate --explain``: one row per note saying why TorchSaber judged it so (generator.torchsaber.explainer).

On king-for-a-day ExpertPlus (1 330 notes; the game recorded 9 misses and 4 bad cuts) the explanation must
agree with ``simulate`` note for note and with the calibration tests' good-cut agreement (0.9977,
tests/test_torchsaber_core_replays.py). Uses ``shared/data`` (skips when absent).
"""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

from generator.beatmap import load_beatmap
from generator.replay import read_bsor
from generator.torchsaber import OUTCOME_NAMES, disagreements, explain, simulate
from generator.torchsaber.events import agreement, recorded_outcomes
from psp.cli import main


@pytest.fixture(scope="module")
def king(real_data):
    bm = load_beatmap(real_data / "maps" / "king-for-a-day", "ExpertPlus")
    rec = read_bsor(real_data / "replays" / "king-for-a-day-expertplus.bsor")
    return bm, rec, simulate(bm, rec, device="cpu"), explain(bm, rec, device="cpu")


def _args(real_data, mapdir, replay, *extra):
    return [
        "simulate",
        "--map",
        str(real_data / "maps" / mapdir),
        "--replay",
        str(real_data / "replays" / replay),
        "--device",
        "cpu",
        *extra,
    ]


def test_one_row_per_note_with_simulates_verdicts(king):
    bm, _, res, df = king
    assert len(df) == len(bm.notes) == 1330
    assert list(df["index"]) == list(range(1330))
    assert list(df["verdict"]) == [OUTCOME_NAMES[o] for o in res.outcome]
    good = df["verdict"] == "good"
    assert np.allclose(df.loc[good, "pre"], res.pre[good]) and np.allclose(df.loc[good, "post"], res.post[good])
    assert (df.loc[good, "box"] == "good-cut").all() and (df.loc[df["verdict"] == "miss", "box"] == "none").all()
    assert ((df["angle"] <= df["tolerance"]) | df["tolerance"].isna())[good].all()
    assert df.loc[good, "acc"].between(0, 15).all() and (df.loc[~good, "acc"] == -1).all()


def test_recorded_verdicts_and_agreement_match_the_calibration(king):
    bm, rec, res, df = king
    assert (df["recorded"] == "miss").sum() == 9 and (df["recorded"] == "bad").sum() == 4
    rec_out, _ = recorded_outcomes(bm, rec.events)
    a = agreement(res.outcome, rec_out)
    assert float(df["good_agree"].mean()) == pytest.approx(a["good_agreement"])  # 0.9977
    assert float(df["good_agree"].mean()) >= 0.995
    assert list(df["agree"]) == list(df["verdict"] == df["recorded"])


def test_disagreements_are_exactly_the_differing_notes_and_say_why(king):
    _, _, _, df = king
    dis = disagreements(df)
    assert list(dis["index"]) == list(df.index[df["verdict"] != df["recorded"]])
    assert 1 <= len(dis) <= 5  # measured 3 (one bad cut, two misses)
    assert all(r.startswith(f"game: {g};") and len(r) > 30 for r, g in zip(dis["reason"], dis["recorded"]))
    assert (df["reason"].str.len() > 0).all()
    assert dis["closest"].notna().all() and dis["box_gap"].notna().all()


def test_cli_explain_prints_one_line_per_note(real_data, capsys):
    assert main(_args(real_data, "naughty-little-demon", "naughty-little-demon-easy.bsor", "--explain")) == 0
    out = capsys.readouterr().out
    assert "21 notes:" in out and "good-cut agreement 100.0%" in out
    lines = out.split("21 notes:\n", 1)[1].strip().splitlines()
    assert lines[0].split()[:3] == ["note", "time", "colour/lane,layer/dir"] and len(lines) == 22
    row = re.compile(
        r"^\s+\d+\s+\d+\.\d{3}\s+(red|blue) \d,\d \S+\s+good good yes\s+(left|right)\s+good-cut\s+"
        r"\d+/(60|any)\s+\d+\.\d .* saber through the good-cut box"
    )
    assert all(row.match(line) for line in lines[1:]), lines[1:3]


def test_cli_only_disagreements_json_lists_exactly_them(real_data, king, capsys):
    _, _, _, df = king
    args = _args(real_data, "king-for-a-day", "king-for-a-day-expertplus.bsor", "--only-disagreements", "--json")
    assert main(args) == 0
    d = json.loads(capsys.readouterr().out)
    assert [n["index"] for n in d["notes"]] == list(disagreements(df)["index"])
    n0 = d["notes"][0]
    assert isinstance(n0["color"], int) and n0["verdict"] == n0["outcome"] != n0["recorded"]
    assert n0["agree"] is False and n0["reason"] and {"box", "angle", "tolerance", "closest", "box_gap"} <= set(n0)
    assert d["n_notes"] == 1330


def test_cli_only_disagreements_table_on_a_clean_play(real_data, capsys):
    assert main(_args(real_data, "naughty-little-demon", "naughty-little-demon-easy.bsor", "--only-disagreements")) == 0
    out = capsys.readouterr().out
    assert "0 notes where TorchSaber and the game differ:" in out
