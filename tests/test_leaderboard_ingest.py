"""psp ingest --scores (issue 24, item 1): good and bad score tables, maps, notes; the workspace written whole."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pandas as pd
import pytest
from leaderboard_fixtures import max_score_normal, write_map, zip_map

from generator.errors import TableError, WorkspaceError
from psp.cli import main
from psp.leaderboard.ingest import LeaderboardRequest, ingest_leaderboard, is_leaderboard, read_leaderboard_notes
from psp.leaderboard.scoretable import read_scores
from psp.tables import load_scores
from psp.workspace import Workspace


@pytest.fixture(scope="module")
def maps(tmp_path_factory) -> Path:
    """Three maps: 'alpha' (one Standard difficulty, 20 notes), 'beta' as a zip (Hard 30 notes), 'gamma' (Easy
    16 / Expert 40 notes) and 'unplayed' (Normal, 18 notes) that no table names."""
    root = tmp_path_factory.mktemp("maps")
    write_map(root / "alpha", {"Hard": 20}, bombs=2, walls=1)
    src = write_map(root.parent / "beta-src" / "beta", {"Hard": 30})
    zip_map(src, root / "beta.zip")
    write_map(root / "gamma", {"Easy": 16, "Expert": 40})
    write_map(root / "unplayed", {"Normal": 18})
    return root


def _csv(path: Path, text: str, encoding: str = "utf-8") -> Path:
    path.write_bytes(text.encode(encoding))
    return path


def _run(tmp_path, maps, text, notes=None, name="ws", encoding="utf-8"):
    scores = _csv(tmp_path / f"{name}.csv", text, encoding)
    notes_path = _csv(tmp_path / f"{name}-notes.csv", notes) if notes is not None else None
    return ingest_leaderboard(LeaderboardRequest(scores, [maps], tmp_path / name, notes_path))


def test_scores_in_a_workspace_psp_reads(tmp_path, maps):
    res = _run(tmp_path, maps, "player_id,map_id,score\na,alpha,0.9\nb,alpha,0.8\na,beta,0.7\n")
    ws = Workspace.at(res.workspace)
    assert is_leaderboard(ws) and ws.read_manifest()["kind"] == "psp-leaderboard"
    table = load_scores(ws.human_csv)
    assert sorted(zip(table.frame.player_id, table.frame.map_id, table.frame.score)) == [
        ("a", "alpha", 0.9),
        ("a", "beta", 0.7),
        ("b", "alpha", 0.8),
    ]
    assert set(table.frame.source) == {"human"}
    m = pd.read_csv(ws.maps_csv).set_index("map_id")
    assert m.loc["alpha", "n_notes"] == 20 and m.loc["alpha", "n_bombs"] == 2 and m.loc["alpha", "n_walls"] == 1
    assert m.loc["beta", "difficulty"] == "Hard" and m.loc["beta", "n_plays"] == 1
    assert m.loc["unplayed", "n_plays"] == 0  # kept: a map nobody has scored, to predict
    assert (ws.maps_dir / "beta" / "Info.dat").is_file()  # the zip's files stored as a folder
    s = res.summary
    assert (s["players"], s["maps"], s["plays"]) == (2, 2, 3)
    assert s["plays_per_player"] == {"min": 1, "median": 1.5, "max": 2}
    assert s["maps_without_scores"]["kept"] == ["unplayed"]
    # gamma has two Standard difficulties and the table no difficulty column: not kept, and said why
    assert any("gamma" in m and "difficulty column" in m for m in s["maps_without_scores"]["not_kept"])


def test_accuracy_percent_and_fraction_and_base_score(tmp_path, maps):
    pct = _run(tmp_path, maps, "playerId;mapId;Accuracy\na;alpha;95.5\nb;alpha;88\n", name="pct")
    assert "per cent" in pct.summary["score_scale"]
    assert sorted(load_scores(Workspace.at(pct.workspace).human_csv).frame.score) == [0.88, 0.955]
    assert "at most 1" not in pct.summary["score_scale"]
    stray = _run(tmp_path, maps, "player_id,map_id,accuracy\na,alpha,0.9\nb,alpha,0.8\nc,alpha,95\n", name="stray")
    assert "2 of 3 values are at most 1" in stray.summary["score_scale"]
    frac = _run(tmp_path, maps, "player_id\tmap_id\taccuracy\na\talpha\t0.955\n", name="frac")
    assert "fraction" in frac.summary["score_scale"]
    full = max_score_normal(20)
    base = _run(
        tmp_path,
        maps,
        f"player_id,map_id,base_score\na,alpha,{full}\nb,alpha,{full // 2}\nc,alpha,{full + 1}\n",
        name="base",
    )
    got = load_scores(Workspace.at(base.workspace).human_csv).frame.set_index("player_id").score
    assert got["a"] == 1.0 and got["b"] == pytest.approx((full // 2) / full)
    assert base.summary["skipped_rows"]["scores"] == {"score out of range": 1}  # c beat the maximum
    assert pd.read_csv(Workspace.at(base.workspace).maps_csv).set_index("map_id").loc["alpha", "max_score"] == full


def test_difficulty_column_names_maps_like_the_world(tmp_path, maps):
    res = _run(
        tmp_path,
        maps,
        "player_id,map_id,difficulty,score\na,gamma,Easy,0.9\na,gamma,expert,0.5\nb,gamma,Hard,0.5\nb,alpha,Hard,0.6\n",
        notes="map_id,player_id,t,good,difficulty\ngamma,a,2.0,1,Easy\ngamma,a,2.5,0,Easy\ngamma,b,2.0,1,Easy\n",
    )
    table = load_scores(Workspace.at(res.workspace).human_csv).frame
    assert sorted(table.map_id) == ["alpha-Hard", "gamma-Easy", "gamma-Expert"]
    assert res.summary["skipped_rows"]["scores"] == {"difficulty not in map": 1}  # gamma has no Hard
    assert res.summary["skipped_rows"]["notes"] == {"note of a play not ingested": 1}
    notes = read_leaderboard_notes(Workspace.at(res.workspace))
    assert list(notes.itertuples(index=False, name=None)) == [
        ("a", "gamma-Easy", 2.0, 1, 0),
        ("a", "gamma-Easy", 2.5, 0, 2),
    ]
    # with a difficulty column, unscored Standard difficulties of every given map are kept to predict
    kept = res.summary["maps_without_scores"]["kept"]
    assert "beta-Hard" in kept and "unplayed-Normal" in kept and "gamma-Easy" not in kept


def test_skips_are_counted_with_reasons(tmp_path, maps):
    res = _run(
        tmp_path,
        maps,
        "player_id,map_id,score\na,alpha,0.9\na,alpha,0.7\nb,alpha,1.5\nc,alpha,-0.1\nd,alpha,inf\ne,nowhere,0.5\n",
    )
    assert res.summary["plays"] == 1
    assert res.summary["skipped_rows"]["scores"] == {"score out of range": 3, "duplicate play": 1, "no map": 1}
    sk = pd.read_csv(Workspace.at(res.workspace).leaderboard_skipped)
    assert (
        sk.set_index("line").loc[3, "reason"] == "duplicate play"
        and "line 2 kept" in sk.set_index("line").loc[3, "detail"]
    )
    assert set(sk.line) == {3, 4, 5, 6, 7}


def test_map_that_does_not_parse_is_skipped(tmp_path, maps):
    broken = tmp_path / "more"
    shutil.copytree(maps / "alpha", broken / "broken")
    (broken / "broken" / "HardStandard.dat").write_text("{not json")
    res = ingest_leaderboard(
        LeaderboardRequest(
            _csv(tmp_path / "s.csv", "player_id,map_id,score\na,alpha,0.5\na,broken,0.5\n"),
            [maps, broken],
            tmp_path / "ws",
        )
    )
    assert res.summary["skipped_rows"]["scores"] == {"map does not parse": 1}


@pytest.mark.parametrize(
    "text, field, words",
    [
        ("player,map_id,score\na,alpha,0.5\n", "player_id", "missing column"),
        ("player_id,map_id,points\na,alpha,0.5\n", "score", "no score column"),
        ("player_id,map_id,score\na,alpha,abc\n", "score", "line 2: expected a number"),
        ("player_id,map_id,score\na,alpha,\n", "score", "line 2: expected a number"),
        ("player_id,map_id,score\na,alpha,nan\n", "score", "NaN"),
        ("player_id,map_id,score\n,alpha,0.5\n", "player_id", "line 2: empty value"),
        ("player_id,map_id,score\na,alpha,0.5,9\n", None, "line 2: 4 fields"),
        ("player_id,map_id,score,difficulty\na,alpha,0.5,Insane\n", "difficulty", "unknown difficulty"),
        ("player_id,map_id,score,score\na,alpha,0.5,0.5\n", "score", "more than once"),
        ("player_id,map_id,score\n", None, "no data rows"),
        ("", None, "empty"),
        ("player_id,map_id,score\na,gamma,0.5\n", "difficulty", "several Standard difficulties"),
        ("player_id,map_id,score\na,nowhere,0.5\n", None, "no usable play"),
    ],
)
def test_bad_tables_are_clear_errors_and_write_nothing(tmp_path, maps, text, field, words):
    with pytest.raises(TableError, match=words) as err:
        _run(tmp_path, maps, text)
    if field is not None:
        assert err.value.field == field
    assert err.value.file is not None
    assert not (tmp_path / "ws").exists()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".ws.")]  # no staging folder left


def test_encodings_bom_and_quoted_fields(tmp_path, maps):
    text = 'player_id,map_id,score\n"a, the first",alpha,0.5\r\nb,alpha,0.25\r\n'
    for enc, name in (("utf-8-sig", "bom"), ("utf-16", "u16")):
        res = _run(tmp_path, maps, text, name=name, encoding=enc)
        assert sorted(load_scores(Workspace.at(res.workspace).human_csv).frame.player_id) == ["a, the first", "b"]
    with pytest.raises(TableError, match="not UTF-8"):
        read_scores(_csv(tmp_path / "latin.csv", "player_id,map_id,score\nJosé,alpha,0.5\n", "latin-1"))


def test_notes_errors_name_line_and_field(tmp_path, maps):
    for notes, field in (
        ("map_id,player_id,t,good\nalpha,a,x,1\n", "t"),
        ("map_id,player_id,t,good\nalpha,a,-1,1\n", "t"),
        ("map_id,player_id,t,good\nalpha,a,1.0,2\n", "good"),
        ("map_id,player_id,good\nalpha,a,1\n", "t"),
    ):
        with pytest.raises(TableError) as err:
            _run(tmp_path, maps, "player_id,map_id,score\na,alpha,0.5\n", notes=notes)
        assert err.value.field == field and err.value.file.endswith("ws-notes.csv")
    # alpha's notes are 0.25 s apart from 2.0 s: 2.004 is the first (rounded), 2.25 the second; 999 s, 2.1 s
    # and a second row for the first note have no note left to match
    res = _run(
        tmp_path,
        maps,
        "player_id,map_id,score\na,alpha,0.5\n",
        notes="map_id,player_id,t,good\nalpha,a,2.25,true\nalpha,a,999,1\nalpha,a,2.004,0\nalpha,a,2.1,1\n"
        "alpha,a,2.0,1\n",
    )
    assert res.summary["notes"] == 2 and res.summary["skipped_rows"]["notes"] == {"no note at that time": 3}
    got = read_leaderboard_notes(Workspace.at(res.workspace))
    assert list(zip(got["note"], got["good"])) == [(0, 0), (1, 1)]


def test_out_must_be_new_and_inputs_must_be_unambiguous(tmp_path, maps):
    (tmp_path / "ws").mkdir()
    (tmp_path / "ws" / "x").write_text("")
    with pytest.raises(WorkspaceError, match="not an empty folder"):
        _run(tmp_path, maps, "player_id,map_id,score\na,alpha,0.5\n")
    (tmp_path / "locked").mkdir()
    (tmp_path / "locked" / ".psp.lock").write_text("")  # the CLI's workspace lock (psp.locks) is no content
    res = ingest_leaderboard(
        LeaderboardRequest(
            _csv(tmp_path / "s1.csv", "player_id,map_id,score\na,alpha,0.5\n"), [maps], tmp_path / "locked"
        )
    )
    assert Workspace.at(res.workspace).manifest.is_file() and (tmp_path / "locked" / ".psp.lock").exists()
    twin = tmp_path / "twin"
    shutil.copytree(maps / "alpha", twin / "alpha")
    with pytest.raises(TableError, match="several map inputs"):
        ingest_leaderboard(
            LeaderboardRequest(
                _csv(tmp_path / "s.csv", "player_id,map_id,score\na,alpha,0.5\n"), [maps, twin], tmp_path / "ws2"
            )
        )


def test_cli_summary_json_and_exit_codes(tmp_path, maps, capsys):
    scores = _csv(tmp_path / "s.csv", "player_id,map_id,accuracy\na,alpha,91\nb,alpha,0.5\na,beta,101\n")
    assert main(["ingest", "--scores", str(scores), "--maps", str(maps), "--out", str(tmp_path / "ws"), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["plays"] == 2 and out["skipped_rows"]["scores"] == {"score out of range": 1}
    assert out["score_column"] == "accuracy" and "per cent" in out["score_scale"]
    assert main(["ingest", "--scores", str(scores), "--maps", str(maps), "--out", str(tmp_path / "ws3")]) == 0
    text = capsys.readouterr().out
    assert "2 plays by 2 players on 1 maps" in text and "skipped 1 scores row: score out of range" in text
    assert (
        main(["ingest", "--scores", str(tmp_path / "missing.csv"), "--maps", str(maps), "--out", str(tmp_path / "ws4")])
        == 1
    )
    assert "file not found" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["ingest", "--scores", str(scores), "--replays", str(tmp_path), "--out", str(tmp_path / "ws5")])


def test_real_maps_and_recorded_base_scores(tmp_path, real_data):
    """The shared replays' recorded game scores as a base_score leaderboard on the real maps: As It Was Normal has
    241 notes, all cut, so its maximum is 115 · (1 + 2·4 + 4·8 + 8·228) = 214 475 and the play scores
    209 992 / 214 475; every real map's Standard difficulties are kept as maps nobody has scored."""
    table = _csv(
        tmp_path / "real.csv",
        "player_id,map_id,difficulty,base_score\nplayer-a,as-it-was,Normal,209992\n"
        "player-a,bang,Normal,352363\nplayer-c,king-for-a-day,ExpertPlus,1107043\n",
    )
    res = ingest_leaderboard(LeaderboardRequest(table, [real_data / "maps"], tmp_path / "ws"))
    ws = Workspace.at(res.workspace)
    got = load_scores(ws.human_csv).frame.set_index("map_id")["score"]
    assert max_score_normal(241) == 214_475
    assert got["as-it-was-Normal"] == pytest.approx(209_992 / 214_475)
    assert 0.9 < got["king-for-a-day-ExpertPlus"] < 1.0 and 0.9 < got["bang-Normal"] < 1.0
    maps = pd.read_csv(ws.maps_csv).set_index("map_id")
    assert maps.loc["as-it-was-Normal", "max_score"] == 214_475 and maps.loc["bang-ExpertPlus", "n_plays"] == 0
    assert res.summary["maps_without_scores"]["count"] == len(maps) - 3


def test_beatsaver_names_answer_to_their_key(tmp_path):
    """CustomLevels folders and BeatSaver zips are named "<key> (<song> - <mapper>)"; a table names the key."""
    maps = tmp_path / "CustomLevels"
    write_map(maps / "1a2b (Song - Mapper)", {"Hard": 20})
    zip_map(write_map(tmp_path / "src" / "x", {"Expert": 20}), maps / "3c4d (Other - Someone).zip")
    write_map(maps / "5e6f (Third - Mapper)", {"Easy": 16})
    res = ingest_leaderboard(
        LeaderboardRequest(
            _csv(tmp_path / "s.csv", "player_id,map_id,score\na,1a2b,0.5\na,3c4d,0.4\n"), [maps], tmp_path / "ws"
        )
    )
    ws = Workspace.at(res.workspace)
    assert sorted(load_scores(ws.human_csv).frame.map_id) == ["1a2b", "3c4d"]
    assert (ws.maps_dir / "1a2b" / "Info.dat").is_file() and (ws.maps_dir / "3c4d" / "Info.dat").is_file()
    assert res.summary["maps_without_scores"]["kept"] == ["5e6f"]  # listed once, by its key
