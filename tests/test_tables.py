"""Score-table validation: bad tables raise TableError naming the row and column; repeats are averaged."""

from __future__ import annotations

import warnings

import pandas as pd
import pytest

from generator.errors import TableError
from psp.tables import ScoreTable, load_map_features, load_scores, planted_tables

GOOD = "player_id,map_id,score,source,difficulty\np1,m1,0.9,human,Expert\np1,m2,0.5,K,Hard\np2,m1,0.7,P,Expert\n"


def write(tmp_path, text, name="s.csv"):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_loads_good_table_with_extra_columns(tmp_path):
    t = load_scores(write(tmp_path, GOOD))
    assert list(t.frame.columns) == ["player_id", "map_id", "score", "source", "difficulty"]
    assert len(t) == 3 and t.sources == ["K", "P", "human"]
    assert list(t.human.frame["map_id"]) == ["m1"]
    assert t.frame["player_id"].map(type).eq(str).all()


def test_numeric_ids_stay_strings(tmp_path):
    t = load_scores(write(tmp_path, "player_id,map_id,score,source\n007,12,0.5,human\n"))
    assert t.frame["player_id"].iloc[0] == "007"


@pytest.mark.parametrize(
    "text, field, words",
    [
        ("player_id,map_id,source\np1,m1,human\n", "score", "missing column score"),
        ("player_id,map_id,score,source\np1,m1,0.5,human\np1,m2,,human\n", "score", "row 2 (line 3)"),
        ("player_id,map_id,score,source\np1,m1,1.5,human\n", "score", "outside [0, 1]"),
        ("player_id,map_id,score,source\np1,m1,-0.1,human\n", "score", "outside [0, 1]"),
        ("player_id,map_id,score,source\np1,m1,abc,human\n", "score", "expected a number, got 'abc'"),
        ("player_id,map_id,score,source\np1,m1,0.5,human\np2,m1,0.5,robot\n", "source", "unknown source 'robot'"),
        ("player_id,map_id,score,source\np1,,0.5,human\n", "map_id", "row 1 (line 2): empty value"),
    ],
)
def test_bad_tables_name_row_and_column(tmp_path, text, field, words):
    path = write(tmp_path, text)
    with pytest.raises(TableError) as exc:
        load_scores(path)
    assert exc.value.field == field
    assert words in exc.value.problem
    assert exc.value.file == str(path)


def test_nan_score_literal(tmp_path):
    with pytest.raises(TableError, match="row 1 .*NaN"):
        load_scores(write(tmp_path, "player_id,map_id,score,source\np1,m1,NaN,human\n"))


def test_duplicates_averaged_with_warning(tmp_path):
    text = "player_id,map_id,score,source\np1,m1,0.4,human\np1,m1,0.8,human\np1,m1,0.1,K\n"
    with pytest.warns(UserWarning, match="averaged 2 repeated rows into 1"):
        t = load_scores(write(tmp_path, text))
    human = t.human.frame
    assert len(t) == 2 and human["score"].iloc[0] == pytest.approx(0.6)


def test_missing_file_and_default_source(tmp_path):
    with pytest.raises(TableError, match="file not found"):
        load_scores(tmp_path / "nope.csv")
    t = load_scores(write(tmp_path, "player_id,map_id,score\np1,m1,0.5\n"), default_source="human")
    assert t.frame["source"].tolist() == ["human"]


def test_parquet_round_trip(tmp_path):
    pytest.importorskip("pyarrow")
    df = pd.read_csv(write(tmp_path, GOOD))
    df.to_parquet(tmp_path / "s.parquet")
    assert len(load_scores(tmp_path / "s.parquet")) == 3
    df.loc[1, "score"] = 3.0
    df.to_parquet(tmp_path / "bad.parquet")
    with pytest.raises(TableError, match="row 2: score 3.0"):
        load_scores(tmp_path / "bad.parquet")


def test_map_features(tmp_path):
    path = write(tmp_path, "map_id,difficulty,nps,name\nm1,3,4.5,a\nm2,4,6.0,b\n", "maps.csv")
    f = load_map_features(path)
    assert list(f.columns) == ["difficulty", "nps"] and f.loc["m2", "nps"] == 6.0
    with pytest.raises(TableError, match="expected a numeric column"):
        load_map_features(path, ["name"])


def test_planted_tables_are_valid_and_seeded():
    h, s = planted_tables(n_players=20, n_maps=10, seed=3)
    h2, _ = planted_tables(n_players=20, n_maps=10, seed=3)
    pd.testing.assert_frame_equal(h.frame, h2.frame)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ScoreTable.from_frame(pd.concat([h.frame, s.frame]))
    offset = (s.frame[s.frame.source == "K"]["score"].to_numpy() - h.frame["truth"].to_numpy()).mean()
    assert offset == pytest.approx(0.1, abs=0.02)
