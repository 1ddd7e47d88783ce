"""psp ingest: replays + maps → a workspace of real plays (issue 13, item 1).

Tests that need ../shared/data skip when it is absent; every input they alter is built in tmp_path.
"""

from __future__ import annotations

import json
import shutil
import struct
import zipfile
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from generator.errors import MapError
from generator.ingest.maps import FoundMap, beatsaver_hash, extract_zip, read_map
from generator.ingest.replays import play_problem
from generator.replay.types import NoteEvents, Recording
from psp.cli import main
from psp.ingest import IngestRequest, ingest
from psp.workspace import Workspace

WITH_MAPS = {
    "as-it-was-normal.bsor": "as-it-was-Normal",
    "bang-normal.bsor": "bang-Normal",
    "king-for-a-day-expertplus.bsor": "king-for-a-day-ExpertPlus",
    "naughty-little-demon-easy.bsor": "naughty-little-demon-Easy",
}
SMALL = "naughty-little-demon-easy.bsor"  # 21 notes: quick to score


def run_ingest(replays, maps, out):
    return ingest(IngestRequest([Path(p) for p in replays], [Path(p) for p in maps], Path(out)), progress=False)


def by_file(result) -> dict[str, object]:
    return {Path(r.file).name: r for r in result.rows}


@pytest.fixture(scope="module")
def shared_ws(real_data, tmp_path_factory):
    out = tmp_path_factory.mktemp("ingest") / "ws"
    res = run_ingest([real_data / "replays"], [real_data / "maps"], out)
    return res, out


# ---------------------------------------------------------------- the shared data


def test_beatsaver_hash_equals_the_replays_song_hash(real_data):
    from generator.replay.load import load_recording

    for name, mid in WITH_MAPS.items():
        rec = load_recording(real_data / "replays" / name)
        folder = real_data / "maps" / mid.rsplit("-", 1)[0]
        assert beatsaver_hash(read_map(FoundMap(folder, folder, folder.name)).info) == rec.metadata["song_hash"]


def test_shared_replays_become_plays(shared_ws):
    res, out = shared_ws
    rows = by_file(res)
    for name, mid in WITH_MAPS.items():
        r = rows[name]
        assert r.status == "ingested" and r.map_id == mid, r
        assert 0.9 < r.score <= 1.0 and r.recorded_score > 0
    for name in ("jungle-fury-expertplus.bsor", "jungle-fury-expertplus.xror"):
        assert rows[name].status == "skipped" and "no map" in rows[name].reason
    assert rows["werewolf-howls"].status == "skipped" and "no replay of this map" in rows["werewolf-howls"].reason
    assert res.n_ingested == 4 and res.any_plays
    ws = Workspace.at(out)
    man = json.loads(ws.manifest.read_text())
    assert man["kind"] == "psp-replays" and man["counts"]["plays"] == 4 and man["counts"]["players"] == 2
    human = pd.read_csv(ws.human_csv)
    assert list(human.columns) == ["player_id", "map_id", "score", "source"]
    assert set(human["map_id"]) == set(WITH_MAPS.values()) and set(human["source"]) == {"human"}
    players = pd.read_csv(ws.players_csv)
    assert set(players["player_id"]) == {"player-a", "player-c"}
    assert not any("name" in c for c in players.columns)
    maps = pd.read_csv(ws.maps_csv)
    assert set(maps["map_id"]) == set(WITH_MAPS.values())
    index = pd.read_csv(ws.replay_index)
    assert (index["recorded_score"] > 0).all() and index["score"].between(0, 1).all()
    king = index[index["map_id"] == "king-for-a-day-ExpertPlus"].iloc[0]
    assert king["good_agreement"] > 0.99
    # the skipped inputs are kept beside the store, and the human table is what psp's tables accept
    skipped = pd.read_csv(ws.replay_skipped)
    assert skipped["reason"].str.contains("no map").sum() == 2
    from psp.tables import load_scores

    assert len(load_scores(ws.human_csv).frame) == 4


def test_play_store_files_and_play_source(shared_ws):
    from psp.playermodel import open_source

    _, out = shared_ws
    ws = Workspace.at(out)
    index = pd.read_csv(ws.replay_index, dtype={"file_hash": str})
    for h in index["file_hash"]:
        with np.load(ws.replay_plays_dir / f"{h}.npz") as z:
            assert z["poses"].ndim == 3 and z["poses"].shape[1:] == (3, 7)
            assert np.allclose(np.diff(z["times"]), 1 / 60)
            assert z["outcome"].shape == z["swing"].shape == z["recorded"].shape
    source, reader = open_source(ws)
    plays = source.plays()
    assert len(plays) == 4 and list(plays.columns) == ["player_id", "map_id", "score"]
    bm = source.beatmap("bang-Normal")
    (traj,) = source.trajectories("bang-Normal", ["player-a"], bm)
    assert traj.poses.shape == (traj.times.shape[0], 3, 7) and 1.0 < traj.height < 2.5
    ident = source.identity()
    assert ident["kind"] == "psp-replays" and ident["plays"] == 4
    assert "height" in reader.players.columns
    from generator.model.cache import build_cache  # the player model's cache reads the store as it reads a world

    cache = build_cache(source, plays.assign(role="train"), ident, stride=4, workers=1, progress=False)
    assert cache.keyframes.shape[1] == 27 and len(cache.kf_off) == 5


def test_train_generator_and_fit_on_four_plays(shared_ws, tmp_path, capsys):
    """Four plays are too few for the paper split: psp fit says so (exit != 0); psp train-generator still trains
    on all of them, says that no held-out validation was possible, and writes no split for fit to reuse."""
    ws_dir = tmp_path / "ws"
    shutil.copytree(shared_ws[1], ws_dir)
    assert main(["fit", "--workspace", str(ws_dir), "--quiet"]) != 0
    assert "4 human plays (2 players, 4 maps) are too few to split" in capsys.readouterr().err
    rc = main(["train-generator", "--workspace", str(ws_dir), "--preset", "micro", "--steps", "2", "--quiet", "--json"])
    res = json.loads(capsys.readouterr().out)
    assert rc == 0 and res["steps"] == 2 and res["cache_plays"] == 4
    assert "too few to split" in res["validation"]["skipped"]
    ws = Workspace.at(ws_dir)
    assert ws.generator_paths().checkpoint.exists() and not (ws.splits_dir / "paper").exists()


def test_rerun_adds_nothing(shared_ws, real_data):
    res0, out = shared_ws
    ws = Workspace.at(out)
    before = {p: p.read_bytes() for p in (ws.human_csv, ws.replay_index, ws.maps_csv, ws.manifest)}
    res = run_ingest([real_data / "replays"], [real_data / "maps"], out)
    assert res.n_ingested == 0 and res.n_present == 4 and res.any_plays
    assert {p: p.read_bytes() for p in before} == before
    assert len(list(ws.replay_plays_dir.glob("*.npz"))) == 4
    assert not list(out.rglob("*.tmp"))


def test_cli_table_and_exit_codes(real_data, tmp_path, capsys):
    rc = main(
        [
            "ingest",
            "--replays",
            str(real_data / "replays" / SMALL),
            str(real_data / "replays" / "jungle-fury-expertplus.xror"),
            "--maps",
            str(real_data / "maps" / "naughty-little-demon"),
            "--out",
            str(tmp_path / "ws"),
            "--no-progress",
        ]
    )
    out = capsys.readouterr().out
    assert rc == 0 and "ingested" in out and "no map" in out and "naughty-little-demon-Easy" in out
    rc = main(
        [
            "ingest",
            "--replays",
            str(real_data / "replays" / "jungle-fury-expertplus.xror"),
            "--maps",
            str(real_data / "maps" / "bang"),
            "--out",
            str(tmp_path / "none"),
            "--json",
        ]
    )
    cap = capsys.readouterr()
    assert rc == 1 and "no replay was ingested" in cap.err
    d = json.loads(cap.out)
    assert d["ingested"] == 0 and d["skipped"] >= 1
    assert not (tmp_path / "none" / "manifest.json").exists()


def test_help_has_examples(capsys):
    with pytest.raises(SystemExit) as e:
        main(["ingest", "--help"])
    assert e.value.code == 0 and "examples:" in capsys.readouterr().out


# ---------------------------------------------------------------- inputs built in tmp_path


def _zip_folder(src: Path, dest: Path, prefix: str = "") -> Path:
    with zipfile.ZipFile(dest, "w") as z:
        for f in sorted(src.iterdir()):
            z.write(f, prefix + f.name)
    return dest


def test_zip_of_a_shared_map_folder(real_data, tmp_path):
    z = _zip_folder(real_data / "maps" / "naughty-little-demon", tmp_path / "1a2b (Naughty little demon).zip")
    res = run_ingest([real_data / "replays" / SMALL], [z], tmp_path / "ws")
    r = by_file(res)[SMALL]
    assert r.status == "ingested" and r.map_id == "1a2b-naughty-little-demon-Easy"
    assert (Workspace.at(tmp_path / "ws").replay_maps_dir / "1a2b-naughty-little-demon" / "Info.dat").is_file()


def test_zip_slip_and_absolute_paths_are_skipped(real_data, tmp_path):
    src = real_data / "maps" / "naughty-little-demon"
    zs = []
    for k, bad in enumerate(("../escape.dat", "/etc/evil.dat", "sub/../../escape.dat", "..\\escape.dat")):
        z = _zip_folder(src, tmp_path / f"slip{k}.zip")
        with zipfile.ZipFile(z, "a") as zf:
            zf.writestr(zipfile.ZipInfo(bad), b"{}")
        zs.append(z)
    (tmp_path / "notazip.zip").write_bytes(b"PK\x03\x04 not really")
    res = run_ingest([real_data / "replays" / SMALL], zs + [tmp_path / "notazip.zip"], tmp_path / "ws")
    rows = by_file(res)
    for z in zs:
        assert rows[z.name].status == "skipped" and "unsafe zip" in rows[z.name].reason
    assert rows["notazip.zip"].status == "skipped" and "zip" in rows["notazip.zip"].reason
    assert "no map" in rows[SMALL].reason and not res.any_plays
    assert not (tmp_path / "escape.dat").exists() and not (tmp_path.parent / "escape.dat").exists()


def test_extract_zip_rejects_links(tmp_path):
    z = tmp_path / "link.zip"
    with zipfile.ZipFile(z, "w") as zf:
        info = zipfile.ZipInfo("Info.dat")
        info.external_attr = 0o120777 << 16
        zf.writestr(info, "/etc/passwd")
    with pytest.raises(MapError, match="symbolic link"):
        extract_zip(z, tmp_path / "x")


def _bsor_copy(real_data: Path, name: str, dest: Path) -> tuple[bytearray, int]:
    """Bytes of a shared BSOR and the offset where its info section ends (just before the frames section)."""
    from generator.replay.load import load_recording

    rec = load_recording(real_data / "replays" / name)
    return bytearray((real_data / "replays" / name).read_bytes()), int(rec.metadata["section_offsets"]["frames"])


def test_bad_replays_are_skipped_with_reasons(real_data, tmp_path):
    data, end = _bsor_copy(real_data, SMALL, tmp_path)
    d = tmp_path / "replays"
    d.mkdir()
    (d / "truncated.bsor").write_bytes(bytes(data[: len(data) // 2]))
    (d / "garbage.bsor").write_bytes(b"\x00" * 64)
    failed = bytearray(data)
    struct.pack_into("<f", failed, end - 8, 12.5)  # info.failTime
    (d / "failed.bsor").write_bytes(bytes(failed))
    practice = bytearray(data)
    struct.pack_into("<f", practice, end - 12, 5.0)  # info.startTime
    (d / "practice-start.bsor").write_bytes(bytes(practice))
    fast = bytearray(data)
    struct.pack_into("<f", fast, end - 4, 1.2)  # info.speed
    (d / "practice-speed.bsor").write_bytes(bytes(fast))
    res = run_ingest([d], [real_data / "maps" / "naughty-little-demon"], tmp_path / "ws")
    rows = by_file(res)
    assert "unreadable" in rows["truncated.bsor"].reason and rows["truncated.bsor"].status == "skipped"
    assert "unreadable" in rows["garbage.bsor"].reason
    assert "failed play" in rows["failed.bsor"].reason
    assert "practice mode (start time" in rows["practice-start.bsor"].reason
    assert "practice mode (speed 1.2)" in rows["practice-speed.bsor"].reason
    assert not res.any_plays and not (tmp_path / "ws" / "manifest.json").exists()


def test_difficulty_the_map_lacks(real_data, tmp_path):
    data, end = _bsor_copy(real_data, "as-it-was-normal.bsor", tmp_path)
    at = bytes(data[:end]).find(b"Normal")
    assert at > 0
    data[at : at + 6] = b"Expert"  # as-it-was has Easy, Normal, Hard
    (tmp_path / "expert.bsor").write_bytes(bytes(data))
    res = run_ingest([tmp_path / "expert.bsor"], [real_data / "maps" / "as-it-was"], tmp_path / "ws")
    r = by_file(res)["expert.bsor"]
    assert r.status == "skipped" and "no difficulty 'Expert'" in r.reason
    assert "none of its replays" in by_file(res)["as-it-was"].reason


def test_same_file_twice_and_new_files_added_later(real_data, tmp_path):
    d = tmp_path / "r"
    d.mkdir()
    shutil.copyfile(real_data / "replays" / SMALL, d / "a.bsor")
    shutil.copyfile(real_data / "replays" / SMALL, d / "b.bsor")
    res = run_ingest([d], [real_data / "maps" / "naughty-little-demon"], tmp_path / "ws")
    rows = by_file(res)
    assert rows["a.bsor"].status == "ingested" and "same file" in rows["b.bsor"].reason
    # a later run with a new replay of a stored map needs no --maps
    res = run_ingest([real_data / "replays" / "as-it-was-normal.bsor", d], [], tmp_path / "ws")
    assert "no map" in by_file(res)["as-it-was-normal.bsor"].reason
    res = run_ingest(
        [real_data / "replays" / "as-it-was-normal.bsor"], [real_data / "maps" / "as-it-was"], tmp_path / "ws"
    )
    assert by_file(res)["as-it-was-normal.bsor"].status == "ingested"
    assert len(pd.read_csv(Workspace.at(tmp_path / "ws").human_csv)) == 2


def test_refuses_a_world_workspace(tmp_path):
    from generator.errors import WorkspaceError

    (tmp_path / "ws").mkdir()
    (tmp_path / "ws" / "manifest.json").write_text(json.dumps({"kind": "psp-world"}))
    with pytest.raises(WorkspaceError, match="psp ingest"):
        run_ingest([tmp_path], [], tmp_path / "ws")


# ---------------------------------------------------------------- the play rules (no data needed)


def _rec(**meta) -> Recording:
    base = {
        "difficulty": "Expert",
        "mode": "Standard",
        "song_hash": "A" * 40,
        "modifiers": [],
        "info": {"failTime": 0.0, "startTime": 0.0, "speed": 0.0},
    }
    base.update(meta)
    return Recording(np.zeros(2), np.zeros((2, 3, 7)), 60.0, 1.7, False, NoteEvents.empty(), metadata=base)


@pytest.mark.parametrize(
    "meta,expect",
    [
        ({}, None),
        ({"modifiers": ["DA", "GN", "BE", "IF"]}, None),
        ({"info": {"failTime": 0.0, "startTime": 0.0, "speed": 1.0}}, None),
        ({"modifiers": ["FS"]}, "modifier FS"),
        ({"modifiers": ["SF"]}, "modifier SF"),
        ({"modifiers": ["SS"]}, "modifier SS"),
        ({"modifiers": ["NF"]}, "no fail"),
        ({"modifiers": ["DA", "NB"]}, "modifier NB"),
        ({"mode": "360Degree"}, "unsupported characteristic"),
        ({"mode": "90Degree"}, "unsupported characteristic"),
        ({"info": {"failTime": 3.0}}, "failed play"),
        ({"info": {"speed": 0.5}}, "practice mode (speed 0.5)"),
        ({"info": {}}, None),  # XROR: no fail time, start time or speed recorded
    ],
)
def test_play_problem(meta, expect):
    got = play_problem(_rec(**meta))
    assert got is None if expect is None else expect in got
