"""``psp simulate``: JSON contract, summary table, and clear errors for bad input."""

from __future__ import annotations

import json

import pytest

from psp.cli import main

KEYS = {
    "score",
    "n_notes",
    "n_good",
    "n_bad",
    "n_miss",
    "bomb_hits",
    "wall_hits",
    "notes",
    "game_score_estimate",
    "recorded_score",
}
NOTE_KEYS = {"index", "time", "x", "y", "color", "direction", "outcome", "pre", "post", "swing"}


def _args(real_data, *extra, replay="naughty-little-demon-easy.bsor", mapdir="naughty-little-demon"):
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


def test_json_output(real_data, capsys):
    assert main(_args(real_data, "--json")) == 0
    d = json.loads(capsys.readouterr().out)
    assert KEYS <= set(d)
    assert d["n_notes"] == 21 == len(d["notes"]) == d["n_good"] + d["n_bad"] + d["n_miss"]
    assert d["n_good"] == 21 and d["recorded_score"] == 11766
    assert abs(d["game_score_estimate"] - 11766) < 0.02 * 11766
    assert 0.9 < d["score"] <= 1.0
    n0 = d["notes"][0]
    assert set(n0) == NOTE_KEYS and n0["index"] == 0
    assert all(n["outcome"] in ("good", "bad", "miss") for n in d["notes"])
    assert all(0.0 <= n["pre"] <= 1.0 and 0.0 <= n["post"] <= 1.0 for n in d["notes"])
    times = [n["time"] for n in d["notes"]]
    assert times == sorted(times)
    # swing = 0.7 pre + 0.3 post for good normal notes
    assert all(abs(n["swing"] - (0.7 * n["pre"] + 0.3 * n["post"])) < 1e-5 for n in d["notes"])


def test_table_output_and_explicit_difficulty(real_data, capsys):
    assert main(_args(real_data, "--difficulty", "Easy", "--characteristic", "Standard")) == 0
    out = capsys.readouterr().out
    assert "21: 21 good, 0 bad, 0 miss" in out and "good-cut agreement 100.0%" in out and "11,766 recorded" in out


def test_unknown_difficulty_is_a_clear_error(real_data, capsys):
    assert main(_args(real_data, "--difficulty", "Impossible")) == 1
    err = capsys.readouterr().err
    assert err.startswith("error:") and "Impossible" in err and "Traceback" not in err


def test_truncated_replay_is_a_clear_error(real_data, tmp_path, capsys):
    data = (real_data / "replays" / "naughty-little-demon-easy.bsor").read_bytes()
    bad = tmp_path / "cut.bsor"
    bad.write_bytes(data[: len(data) // 3])
    rc = main(
        ["simulate", "--map", str(real_data / "maps" / "naughty-little-demon"), "--replay", str(bad), "--device", "cpu"]
    )
    err = capsys.readouterr().err
    assert rc == 1 and "cut.bsor" in err and "Traceback" not in err


def test_missing_map_folder_is_a_clear_error(real_data, tmp_path, capsys):
    rc = main(
        [
            "simulate",
            "--map",
            str(tmp_path / "nowhere"),
            "--replay",
            str(real_data / "replays" / "naughty-little-demon-easy.bsor"),
            "--device",
            "cpu",
        ]
    )
    err = capsys.readouterr().err
    assert rc == 1 and err.startswith("error:") and "Traceback" not in err


def test_help_lists_examples(capsys):
    with pytest.raises(SystemExit) as e:
        main(["simulate", "--help"])
    assert e.value.code == 0
    out = capsys.readouterr().out
    assert "--replay" in out and "examples:" in out
