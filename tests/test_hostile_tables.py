"""Hostile score tables (issue 28): every bad value is a TableError naming file, row and column, or a table read
exactly as meant (BOMs, other delimiters with a warning) — never a silent wrong table."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from generator.errors import TableError
from psp import tables
from psp.tables import load_scores

HEAD = "player_id,map_id,score,source\n"
REPO = Path(__file__).resolve().parents[1]


def write(tmp_path, text: str | bytes, name="s.csv") -> Path:
    p = tmp_path / name
    p.write_bytes(text if isinstance(text, bytes) else text.encode())
    return p


@pytest.mark.parametrize(
    "row, field, words",
    [
        ("p1,m1,nan,human", "score", "NaN"),
        ("p1,m1,NaN,human", "score", "NaN"),
        ("p1,m1,inf,human", "score", "not finite"),
        ("p1,m1,-inf,human", "score", "not finite"),
        ("p1,m1,Infinity,human", "score", "not finite"),
        ("p1,m1,-0.0001,human", "score", "outside [0, 1]"),
        ("p1,m1,1.0000001,human", "score", "outside [0, 1]"),
        ("p1,m1,1e308,human", "score", "outside [0, 1]"),
        ("p1,m1,1e999,human", "score", "not finite"),
        ("p1,m1,0x1,human", "score", "expected a number"),
        ("p1,m1,0.5.1,human", "score", "expected a number"),
        ("p1,m1,True,human", "score", "expected a number"),
        ("p1,m1,,human", "score", "NaN/empty"),
        ("p1,,0.5,human", "map_id", "empty value"),
        ("  ,m1,0.5,human", "player_id", "empty value"),
        ("p" + "9" * 300 + ",m1,0.5,human", "player_id", "longer than 256 characters"),
        ('"p\x01x",m1,0.5,human', "player_id", "control characters"),
        ('"p\nx",m1,0.5,human', "player_id", "control characters"),
        ("p1,m1,0.5,Human", "source", "unknown source 'Human'"),
        ("player_id,map_id,score,source", "score", "expected a number, got 'score'"),  # two files concatenated
    ],
)
def test_bad_values_name_file_row_and_column(tmp_path, row, field, words):
    path = write(tmp_path, HEAD + "p0,m0,0.5,human\n" + row + "\n")
    with pytest.raises(TableError) as ei:
        load_scores(path)
    assert ei.value.field == field and words in ei.value.problem, ei.value
    assert ei.value.file == str(path)
    assert "row 2 (line 3)" in ei.value.problem


def test_huge_numeric_ids_are_kept_digit_for_digit(tmp_path):
    steam = "76561198000000001"  # 17 digits: a float would make it ...000000000
    t = load_scores(write(tmp_path, HEAD + f"{steam},99999999999999999999999,0.5,human\n"))
    assert t.frame.player_id.iloc[0] == steam and t.frame.map_id.iloc[0] == "9" * 23


def test_mixed_types_in_a_parquet_table(tmp_path):
    path = tmp_path / "t.parquet"
    pd.DataFrame({"player_id": [1.0, 2.0], "map_id": ["m1", "m2"], "score": [0.5, 0.6], "source": "human"}).to_parquet(
        path
    )
    assert list(load_scores(path).frame.player_id) == ["1", "2"]  # 1.0 is the player "1", as in a CSV
    pd.DataFrame(
        {"player_id": [7.6561198e16, 2.0], "map_id": ["m1", "m2"], "score": [0.5, 0.6], "source": "human"}
    ).to_parquet(path)
    with pytest.raises(TableError, match="floating-point number") as ei:
        load_scores(path)
    assert ei.value.field == "player_id"
    pd.DataFrame(
        {"player_id": ["p1", "p2"], "map_id": ["m1", "m2"], "score": [True, False], "source": "human"}
    ).to_parquet(path)
    with pytest.raises(TableError, match="boolean"):
        load_scores(path)
    frame = pd.DataFrame(
        {
            "player_id": ["p1", "p2"],
            "map_id": ["m1", "m2"],
            "score": pd.Series([0.5, True], dtype=object),
            "source": "human",
        }
    )
    with pytest.raises(TableError, match="row 2: expected a number, got a boolean"):
        tables.ScoreTable.from_frame(frame)


def test_a_corrupt_parquet_file_is_a_table_error(tmp_path):
    with pytest.raises(TableError, match="cannot read"):
        load_scores(write(tmp_path, b"PAR1 not really parquet PAR1", "t.parquet"))


@pytest.mark.parametrize(
    "bom, encoding", [(b"\xef\xbb\xbf", "utf-8"), (b"\xff\xfe", "utf-16-le"), (b"\xfe\xff", "utf-16-be")]
)
def test_byte_order_marks_are_read(tmp_path, bom, encoding):
    path = write(tmp_path, bom + (HEAD + "p1,m1,0.5,human\n").encode(encoding))
    t = load_scores(path)
    assert list(t.frame.columns[:4]) == ["player_id", "map_id", "score", "source"]
    assert t.frame.score.tolist() == [0.5]


@pytest.mark.parametrize(
    "sep, name, score",
    [(";", "semicolon", "0,5"), (";", "semicolon", "0.5"), ("\t", "tab", "0.5"), ("|", "pipe", "0.5")],
)
def test_other_delimiters_are_read_with_a_warning(tmp_path, sep, name, score):
    path = write(
        tmp_path,
        sep.join(["player_id", "map_id", "score", "source"])
        + "\n"
        + sep.join(["p1", "m1", score, "human"])
        + "\n"
        + sep.join(["p2", "m1", "1", "human"])
        + "\n",
    )
    with pytest.warns(UserWarning, match=f"{name}-delimited"):
        t = load_scores(path)
    assert t.frame.score.tolist() == [0.5, 1.0] and t.frame.player_id.tolist() == ["p1", "p2"]


def test_an_unknown_delimiter_is_refused_naming_what_was_found(tmp_path):
    with pytest.raises(TableError, match="missing columns") as ei:
        load_scores(write(tmp_path, "player_id:map_id:score:source\np1:m1:0.5:human\n"))
    assert "player_id:map_id:score:source" in ei.value.problem


def test_a_row_with_too_many_fields_is_a_table_error(tmp_path):
    with pytest.raises(TableError, match="cannot read table"):
        load_scores(write(tmp_path, HEAD + "p1,m1,0.5,human\np1,m2,0.5,human,extra,more\n"))


@pytest.mark.parametrize("text", [b"", b"\n\n", b"\xff\xfe\xff\xd8garbage", b"\x00" * 64])
def test_empty_or_binary_files_are_table_errors(tmp_path, text):
    with pytest.raises(TableError):
        load_scores(write(tmp_path, text))


def test_a_folder_is_a_table_error(tmp_path):
    (tmp_path / "d.csv").mkdir()
    with pytest.raises(TableError, match="folder"):
        load_scores(tmp_path / "d.csv")


def test_rows_past_the_limit_are_refused_before_parsing(tmp_path, monkeypatch):
    monkeypatch.setattr(tables, "MAX_TABLE_ROWS", 1000)
    ok = write(tmp_path, HEAD + "".join(f"p{i},m1,0.5,human\n" for i in range(1000)), "ok.csv")
    assert len(load_scores(ok)) == 1000
    big = write(tmp_path, HEAD + "".join(f"p{i},m1,0.5,human\n" for i in range(1001)), "big.csv")
    with pytest.raises(TableError, match="more than 1,000 rows"):
        load_scores(big)
    pq = tmp_path / "big.parquet"
    pd.DataFrame(
        {"player_id": [f"p{i}" for i in range(1001)], "map_id": "m1", "score": 0.5, "source": "human"}
    ).to_parquet(pq)
    with pytest.raises(TableError, match="more than 1,000 rows"):
        load_scores(pq)


def test_no_bad_value_slips_through_a_valid_looking_table(tmp_path):
    """A table whose one bad cell is anywhere: always refused (the row named), never read around."""
    rng = np.random.default_rng(28)
    bads = ["nan", "inf", "-1", "2", "x", "", "1e400"]
    for trial in range(20):
        n = int(rng.integers(2, 50))
        rows = [f"p{i},m{i % 7},{rng.random():.3f},human" for i in range(n)]
        k = int(rng.integers(0, n))
        rows[k] = f"p{k},m{k % 7},{bads[trial % len(bads)]},human"
        with pytest.raises(TableError) as ei:
            load_scores(write(tmp_path, HEAD + "\n".join(rows) + "\n"))
        assert f"row {k + 1} (line {k + 2})" in ei.value.problem


@pytest.mark.slow
def test_ten_million_rows_are_refused_in_bounded_memory_and_time(tmp_path):
    """A real 10 M-row CSV (≈ 230 MB): refused by the streaming line count, in a child whose peak RSS is
    measured."""
    path = tmp_path / "10M.csv"
    block = "".join(f"p{i:07d},m{i % 977:04d},0.5,human\n" for i in range(100_000)).encode()
    with open(path, "wb") as f:
        f.write(HEAD.encode())
        for _ in range(100):
            f.write(block)
    code = (
        "import resource,sys,time; from psp.tables import load_scores; from generator.errors import TableError\n"
        "t=time.time()\ntry:\n    load_scores(sys.argv[1]); print('READ')\n"
        "except TableError as e: print('REFUSED', e)\n"
        "print('RSS_MB', resource.getrusage(resource.RUSAGE_SELF).ru_maxrss // 1024, 'S', round(time.time()-t, 2))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code, str(path)],
        capture_output=True,
        text=True,
        cwd=REPO,
        env={**os.environ, "PYTHONPATH": str(REPO)},
        timeout=300,
    )
    assert "REFUSED" in out.stdout and "more than 5,000,000 rows" in out.stdout, out.stdout + out.stderr
    rss = int(out.stdout.split("RSS_MB")[1].split()[0])
    assert rss < 400, out.stdout
    print(out.stdout)


def test_ids_that_look_like_missing_values_keep_their_names(tmp_path):
    """pandas reads NA, None, null, n/a as missing; as IDs they are names (only an empty cell is missing)."""
    t = load_scores(write(tmp_path, HEAD + "NA,null,0.5,human\nNone,n/a,0.25,human\n"))
    assert t.frame.player_id.tolist() == ["NA", "None"] and t.frame.map_id.tolist() == ["null", "n/a"]
    with pytest.raises(TableError, match="row 1 .*NaN"):
        load_scores(write(tmp_path, HEAD + "NA,null,NA,human\n"))
