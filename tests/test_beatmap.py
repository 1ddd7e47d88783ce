"""Map reading (generator.beatmap): real maps, real replays, hand-checked values, errors, mirroring."""

from __future__ import annotations

import json
import logging
import math
import shutil
import time
from pathlib import Path

import numpy as np
import pytest

from generator.beatmap import (
    KIND_ARC_HEAD,
    KIND_CHAIN_HEAD,
    KIND_CHAIN_LINK,
    KIND_NORMAL,
    effective_njs,
    half_jump_beats,
    jump_distance,
    jump_duration,
    load_beatmap,
    mirror,
    read_info,
)
from generator.beatmap.tempo import from_bpm_events, read_audio_data
from generator.errors import MapError

ROTATING = ("360Degree", "90Degree")
# (replay, map folder, difficulty) for every shared replay whose map is shared
REPLAYS = [
    ("as-it-was-normal", "as-it-was", "Normal"),
    ("bang-normal", "bang", "Normal"),
    ("naughty-little-demon-easy", "naughty-little-demon", "Easy"),
    ("king-for-a-day-expertplus", "king-for-a-day", "ExpertPlus"),
]


def maps_dir(real_data: Path) -> Path:
    return real_data / "maps"


def read_bsor(path: Path):
    from bsor.Bsor import make_bsor

    logging.getLogger().setLevel(logging.WARNING)  # py-bsor logs every section at INFO
    with open(path, "rb") as f:
        return make_bsor(f)


# ---------------------------------------------------------------- every shared map parses, counts match the JSON


def _expected_counts(path: Path) -> tuple[int, int, int]:
    """(colour notes incl. chain links, bombs, walls) straight from the raw JSON."""
    d = json.loads(path.read_text(encoding="utf-8"))
    if "_notes" in d or "_version" in d:
        types = [n["_type"] for n in d.get("_notes", [])]
        walls = [o for o in d.get("_obstacles", []) if o["_duration"] > 0 and o["_width"] > 0]
        return sum(t in (0, 1) for t in types), sum(t == 3 for t in types), len(walls)
    if d["version"].startswith("3"):
        links = sum(c["sc"] - 1 for c in d.get("burstSliders", []))
        return len(d.get("colorNotes", [])) + links, len(d.get("bombNotes", [])), len(d.get("obstacles", []))
    links = sum(d["chainsData"][c["ci"]]["c"] - 1 for c in d.get("chains", []))
    return len(d["colorNotes"]) + links, len(d["bombNotes"]), len(d["obstacles"])


def test_every_shared_map_parses_with_counts_matching_the_json(real_data):
    folders = sorted(p for p in maps_dir(real_data).iterdir() if p.is_dir())
    assert len(folders) == 8
    loaded = 0
    for folder in folders:
        info = read_info(folder)
        for di in info.difficulties:
            if di.characteristic in ROTATING:
                with pytest.raises(MapError, match="rotate"):
                    load_beatmap(folder, di.difficulty, di.characteristic)
                continue
            bm = load_beatmap(folder, di.difficulty, di.characteristic)
            n, b, w = _expected_counts(folder / di.filename)
            assert (len(bm.notes), len(bm.bombs), len(bm.walls)) == (n, b, w), (folder.name, di)
            assert np.all(np.diff(bm.notes.time) >= 0) and np.all(np.diff(bm.bombs.time) >= 0)
            assert np.all(np.diff(bm.walls.time) >= 0) and np.all(bm.walls.duration > 0)
            assert bm.characteristic == di.characteristic and bm.difficulty == di.difficulty
            assert bm.song_duration >= (bm.notes.time.max() if len(bm.notes) else 0.0)
            assert bm.metadata["song_name"] == info.song_name
            loaded += 1
    assert loaded == 21 + 8 + 6 + 30  # v2 maps, i-bet, journey, test-track minus 360/90


def test_parsing_is_fast(real_data):
    folder = maps_dir(real_data) / "journey"  # 2 329 notes + 236 walls, v2.6
    load_beatmap(folder, "ExpertPlus")
    t0 = time.perf_counter()
    for _ in range(5):
        bm = load_beatmap(folder, "ExpertPlus")
    per = (time.perf_counter() - t0) / 5
    assert len(bm.notes) > 2000
    assert per < 0.1, f"{per:.3f} s per load (2-core machine under load)"


# ---------------------------------------------------------------- replays are the judge of note times


@pytest.mark.parametrize("replay,folder,difficulty", REPLAYS)
def test_note_times_and_ids_match_the_replay(real_data, replay, folder, difficulty):
    rep = read_bsor(real_data / "replays" / f"{replay}.bsor")
    bm = load_beatmap(maps_dir(real_data) / folder, difficulty)
    assert rep.info.difficulty == difficulty and rep.info.mode == "Standard"
    events = [n for n in rep.notes if n.event_type != 3]  # bombs (type 3) are not colour notes
    assert len(events) == len(bm.notes)
    events.sort(key=lambda n: (n.spawn_time, n.lineIndex, n.noteLineLayer))
    spawn = np.array([n.spawn_time for n in events])
    # BSOR stores float32 seconds: 1.5e-5 s resolution at 250 s; 1e-4 s leaves room and catches any tempo error
    assert np.abs(bm.notes.time - spawn).max() < 1e-4
    ids = np.array([[n.lineIndex, n.noteLineLayer, n.colorType, n.cutDirection] for n in events])
    mine = np.stack([bm.notes.x, bm.notes.y, bm.notes.color, bm.notes.direction], axis=1)
    assert np.array_equal(ids, mine)
    # scoringType 3 = Normal in BSOR (game value + 2); these v2 maps have no arcs/chains
    assert {n.scoringType for n in events} == {3} and np.all(bm.notes.kind == KIND_NORMAL)


def test_king_for_a_day_ignores_editor_bpm_changes(real_data):
    folder = maps_dir(real_data) / "king-for-a-day"
    bm = load_beatmap(folder, "ExpertPlus")
    changes = bm.metadata["_BPMChanges"]
    assert len(changes) == 6 and bm.tempo.bpms.tolist() == [226.0]
    # times at the base BPM: beat × 60 / 226
    assert np.allclose(bm.notes.time, bm.notes.beat * 60.0 / 226.0, rtol=0, atol=1e-12)
    # honouring _BPMChanges would move notes by far more than the replay tolerance: the test can fail
    alt = from_bpm_events(226.0, np.array([c["_time"] for c in changes]), np.array([c["_BPM"] for c in changes]))
    rep = read_bsor(real_data / "replays" / "king-for-a-day-expertplus.bsor")
    spawn = np.sort([n.spawn_time for n in rep.notes if n.event_type != 3])
    assert np.abs(np.sort(alt.to_seconds(bm.notes.beat)) - spawn).max() > 0.5


# ---------------------------------------------------------------- v3 BPM change, by hand


def test_v3_bpm_change_by_hand(real_data):
    folder = maps_dir(real_data) / "i-bet-youll-forget"
    bm = load_beatmap(folder, "ExpertPlus")
    assert bm.version == "3.2.0" and bm.bpm == 195.0
    assert bm.tempo.beats.tolist() == [0.0, 41.0] and bm.tempo.bpms.tolist() == [139.0, 195.0]

    def t_of(beat):
        i = np.flatnonzero(np.isclose(bm.notes.beat, beat))
        assert i.size
        return bm.notes.time[i[0]]

    # before the change (139 BPM from beat 0): beat 9 → 9·60/139 = 3.884892086 s; beat 40 → 17.266187050 s
    assert t_of(9) == pytest.approx(3.884892086, abs=1e-8)
    assert t_of(40) == pytest.approx(17.266187050, abs=1e-8)
    # the change at beat 41 is at 41·60/139 = 17.697841727 s; beat 57 → + 16·60/195 = 22.620918650 s
    # (at 139 BPM throughout it would be 24.604316547 s; at 195 throughout 17.538461538 s)
    assert t_of(41) == pytest.approx(17.697841727, abs=1e-8)
    assert t_of(57) == pytest.approx(22.620918650, abs=1e-8)
    # first obstacle b=41.25 d=14.25 lies after the change: starts at 17.697841727 + 0.25·60/195
    # = 17.774764804 s and lasts 14.25·60/195 = 4.384615385 s
    assert bm.walls.time[0] == pytest.approx(17.774764804, abs=1e-8)
    assert bm.walls.duration[0] == pytest.approx(4.384615385, abs=1e-8)


def test_obstacle_spanning_the_bpm_change_by_hand(real_data, tmp_path):
    src = maps_dir(real_data) / "i-bet-youll-forget"
    shutil.copy(src / "Info.dat", tmp_path / "Info.dat")
    d = json.loads((src / "ExpertPlusStandard.dat").read_text())
    d["obstacles"] = [{"b": 40, "d": 2, "x": 1, "y": 0, "w": 2, "h": 5}]
    (tmp_path / "ExpertPlusStandard.dat").write_text(json.dumps(d))
    bm = load_beatmap(tmp_path, "ExpertPlus")
    # start 40·60/139 = 17.266187050 s; end at beat 42 = 17.697841727 + 60/195 = 18.005534034 s
    # duration 0.739346984 s (neither 2·60/139 = 0.863 nor 2·60/195 = 0.615)
    assert bm.walls.time[0] == pytest.approx(17.266187050, abs=1e-8)
    assert bm.walls.duration[0] == pytest.approx(0.739346984, abs=1e-8)


def test_bpminfo_regions_agree_with_bpm_events(real_data):
    tempo, length, _ = read_audio_data(maps_dir(real_data) / "i-bet-youll-forget" / "BPMInfo.dat")
    # region 0: 41 beats over 780474 samples at 44.1 kHz = 17.6978 s → 41·60·44100/780474 = 138.9999 BPM
    # region 1: 708.5835 beats over 9614934 samples = 218.0257 s → 195.0000 BPM
    assert tempo.bpms == pytest.approx([41 * 60 * 44100 / 780474, 708.5835 * 60 * 44100 / 9614934])
    assert tempo.bpms == pytest.approx([139.0, 195.0], abs=1e-3)
    assert tempo.to_seconds(41.0) == pytest.approx(780474 / 44100)
    assert length == pytest.approx(10395408 / 44100)


def test_chain_links_in_v3(real_data):
    bm = load_beatmap(maps_dir(real_data) / "i-bet-youll-forget", "ExpertPlus")
    # burstSliders[0]: b 595 (x2,y2,c1,d2=left) → tb 595.125 (x0,y0), sc 9, s 1: head + 8 links
    head = np.flatnonzero(bm.notes.kind == KIND_CHAIN_HEAD)
    links = np.flatnonzero(bm.notes.kind == KIND_CHAIN_LINK)
    assert head.size == 1 and links.size == 8
    assert (bm.notes.beat[head[0]], bm.notes.x[head[0]], bm.notes.y[head[0]]) == (595.0, 2, 2)
    lb = np.sort(bm.notes.beat[links])
    assert lb == pytest.approx(595 + 0.125 * np.arange(1, 9) / 8)
    last = links[np.argmax(bm.notes.beat[links])]
    assert (bm.notes.pos_x[last], bm.notes.pos_y[last]) == pytest.approx((0.0, 0.0))
    assert np.all(bm.notes.direction[links] == 8) and np.all(bm.notes.color[links] == 1)
    # Bézier: p0 (2,2), p2 (0,0), |p2-p0| = 2.828, p1 = p0 + left·1.414 = (0.586, 2); link 4 at t=0.5:
    # 0.25·p0 + 0.5·p1 + 0.25·p2 = (0.5 + 0.5·(2 − √2), 1.5) = (0.793, 1.5)
    mid = links[np.argsort(bm.notes.beat[links])[3]]
    assert bm.notes.pos_x[mid] == pytest.approx(0.25 * 2 + 0.5 * (2 - math.sqrt(2)), abs=1e-9)
    assert bm.notes.pos_y[mid] == pytest.approx(0.25 * 2 + 0.5 * 2, abs=1e-9)
    assert len(bm.metadata["arcs"]) == 16 and np.sum(bm.notes.kind == KIND_ARC_HEAD) > 0


# ---------------------------------------------------------------- v4 index references, by hand


def test_v4_index_references_by_hand(real_data):
    folder = maps_dir(real_data) / "test-track-v4"
    info = read_info(folder)
    assert info.version == "4.0.1" and info.bpm == 120 and info.audio_data_file == "AudioData.dat"
    bm = load_beatmap(folder, "ExpertPlus", "Standard")
    # AudioData: 63.999954 beats over 1411199 samples at 44.1 kHz → 119.99999 BPM; beat 4 → 2.0000 s
    bpm = 63.999954 * 60 / (1411199 / 44100)
    assert bm.tempo.bpms[0] == pytest.approx(bpm, rel=1e-12)
    # colorNotes[0] {b4, i0} → colorNotesData[0] {x1 y0 c0 d1}; colorNotes[1] {b4, i1} → {x2 y0 c1 d1}
    # colorNotes[2] {b5, i2} → {x1 y0 c0 d3}; colorNotes[3] {b5, i3} → {x2 y0 c1 d2}
    got = [(bm.notes.beat[k], bm.notes.x[k], bm.notes.y[k], bm.notes.color[k], bm.notes.direction[k]) for k in range(4)]
    assert got == [(4, 1, 0, 0, 1), (4, 2, 0, 1, 1), (5, 1, 0, 0, 3), (5, 2, 0, 1, 2)]
    assert bm.notes.time[0] == pytest.approx(4 * 60 / bpm, abs=1e-12)

    # bombs: EasyNoArrows bombNotes at 59.75 reference bombNotesData 1,2,3,0 → x 0,1,2,3 (data[0] is x3)
    bm = load_beatmap(folder, "Easy", "NoArrows")
    last4 = [(b, x) for b, x in zip(bm.bombs.beat[-4:], bm.bombs.x[-4:])]
    assert last4 == [(59.75, 0), (59.75, 1), (59.75, 2), (59.75, 3)]

    # angle offsets: NormalNoArrows colorNotes[3] {b6, i3} → {x2 y0 c1 d1 a45}; [6] {b8, i6} → a -200
    bm = load_beatmap(folder, "Normal", "NoArrows")
    assert bm.notes.angle[np.flatnonzero(bm.notes.beat == 6)[0]] == 45
    assert sorted(bm.notes.angle[bm.notes.beat == 8].tolist()) == [-200.0, 0.0]

    # chains: ExpertNoArrows chains[0] {hb5 tb5.125 i2 ci0}: head colorNotesData[2] (x2 y1 c1 d1 = down),
    # chainsData[0] {tx2 ty0 c5 s1}: 4 links at beats 5.03125 … 5.125 on the straight drop from y 1 to 0
    # (p1 = (2, 0.5), B(t).y = 1 − t) → y 0.75, 0.5, 0.25, 0; angle 0 (pointing down)
    bm = load_beatmap(folder, "Expert", "NoArrows")
    sel = (bm.notes.kind == KIND_CHAIN_LINK) & (bm.notes.beat > 5) & (bm.notes.beat <= 5.125)
    assert bm.notes.beat[sel] == pytest.approx([5.03125, 5.0625, 5.09375, 5.125])
    assert bm.notes.pos_y[sel] == pytest.approx([0.75, 0.5, 0.25, 0.0])
    assert np.all(bm.notes.pos_x[sel] == 2) and np.allclose(bm.notes.angle[sel], 0)
    head = (bm.notes.beat == 5) & (bm.notes.kind == KIND_CHAIN_HEAD)
    assert head.sum() == 1 and bm.notes.y[head][0] == 1


# ---------------------------------------------------------------- the jump rule


def test_jump_rule_by_hand():
    # as-it-was Normal: 174 BPM (beat 0.344828 s), NJS 13, offset −2: 13·0.344828·4 = 17.93 ≤ 17.999 → 4 beats,
    # + (−2) = 2 beats → jump 1.379310 s, 17.931034 m
    assert half_jump_beats(174, 13, -2) == pytest.approx(2.0)
    assert jump_duration(174, 13, -2) == pytest.approx(1.3793103448)
    assert jump_distance(174, 13, -2) == pytest.approx(17.931034483)
    # bang Normal: 140 BPM, NJS 12, offset 0.7: 12·0.428571·4 = 20.6 > 18 → 2 beats (10.3 m) + 0.7 = 2.7
    assert half_jump_beats(140, 12, 0.7) == pytest.approx(2.7)
    assert jump_distance(140, 12, 0.7) == pytest.approx(12 * 2 * 2.7 * 60 / 140)
    # halving twice: 300 BPM, NJS 30: 30·0.2·4 = 24 → 2 (12 m) → stays 2; 400 BPM NJS 50: 50·0.15·4 = 30 →
    # 2 → 15 ≤ 18 → 2; 100 BPM NJS 50: 50·0.6·4 = 120 → 60 → 30 → 15 → 0.5 beats
    assert half_jump_beats(300, 30, 0) == 2.0 and half_jump_beats(100, 50, 0) == 0.5
    # floor at 0.25 beats
    assert half_jump_beats(120, 10, -5) == 0.25
    # exactly at the threshold: 18 m is above 17.999 → halves
    assert half_jump_beats(60, 4.5, 0) == 2.0
    assert effective_njs(0, "ExpertPlus") == 16 and effective_njs(0, "Expert") == 12
    assert effective_njs(0, "Easy") == 10 and effective_njs(17.5, "Easy") == 17.5


def test_beatmap_jump_fields(real_data):
    bm = load_beatmap(maps_dir(real_data) / "bang", "Normal")
    assert (bm.njs, bm.jump_offset, bm.half_jump_beats) == (12.0, 0.7, pytest.approx(2.7))
    assert bm.jump_duration == pytest.approx(2 * 2.7 * 60 / 140)
    assert bm.jump_distance == pytest.approx(12 * bm.jump_duration)
    # the v4 test track lists NJS 16 for ExpertPlus at 120 BPM: 16·0.5·4 = 32 → 16 m → 2 beats, 2 s, 32 m
    bm = load_beatmap(maps_dir(real_data) / "test-track-v4", "ExpertPlus")
    assert bm.jump_distance == pytest.approx(32.0)


def test_replay_jump_distance_is_the_players_setting(real_data):
    """BSOR ``info.jumpDistance`` is what the player used, not the map default.

    All three player-A replays record the same jump duration (jumpDistance / NJS ≈ 1.003 s, the game's
    fixed-reaction-time option of ~0.5 s) on maps whose rule gives 1.38–2.40 s, so the map rule cannot
    predict a replay's jump: TorchSaber must take it from the replay when it has one.
    """
    durations, rule = [], []
    for replay, folder, difficulty in REPLAYS:
        rep = read_bsor(real_data / "replays" / f"{replay}.bsor")
        bm = load_beatmap(maps_dir(real_data) / folder, difficulty)
        durations.append(rep.info.jumpDistance / bm.njs)
        rule.append(bm.jump_duration)
    assert np.allclose(durations[:3], 1.003, atol=2e-3)
    assert min(rule[:3]) > 1.3
    assert abs(durations[3] - rule[3]) > 0.1  # player C as well (0.929 s vs 1.062 s by the rule)


# ---------------------------------------------------------------- mirroring


def _same(a, b):
    for part in ("notes", "bombs", "walls"):
        pa, pb = getattr(a, part), getattr(b, part)
        for k in pa.__dataclass_fields__:
            va, vb = getattr(pa, k), getattr(pb, k)
            if va.dtype.kind == "f":  # 3 − (3 − p) may differ from p by one rounding
                assert np.allclose(va, vb, rtol=0, atol=1e-12), (part, k)
            else:
                assert np.array_equal(va, vb), (part, k)


def test_mirror_is_an_involution(real_data):
    for folder, diff in (("i-bet-youll-forget", "ExpertPlus"), ("bang", "Normal"), ("test-track-v4", "Normal")):
        char = "NoArrows" if folder == "test-track-v4" else "Standard"
        bm = load_beatmap(maps_dir(real_data) / folder, diff, char)
        twice = mirror(mirror(bm))
        _same(bm, twice)
        assert twice.metadata["left_handed"] is False and mirror(bm).metadata["left_handed"] is True
        _same(mirror(bm), load_beatmap(maps_dir(real_data) / folder, diff, char, left_handed=True))


def _tiny_v3(tmp_path: Path, notes, obstacles=(), chains=()) -> Path:
    """A 120 BPM v3 map folder with one Expert Standard difficulty ``E.dat``."""
    info = {
        "_version": "2.0.0",
        "_songName": "t",
        "_beatsPerMinute": 120,
        "_difficultyBeatmapSets": [
            {
                "_beatmapCharacteristicName": "Standard",
                "_difficultyBeatmaps": [
                    {
                        "_difficulty": "Expert",
                        "_beatmapFilename": "E.dat",
                        "_noteJumpMovementSpeed": 16,
                        "_noteJumpStartBeatOffset": 0,
                    }
                ],
            }
        ],
    }
    (tmp_path / "Info.dat").write_text(json.dumps(info))
    diff = {
        "version": "3.2.0",
        "colorNotes": list(notes),
        "bombNotes": [],
        "obstacles": list(obstacles),
        "burstSliders": list(chains),
        "sliders": [],
        "bpmEvents": [],
    }
    (tmp_path / "E.dat").write_text(json.dumps(diff))
    return tmp_path


def test_mirror_specific_mapping(tmp_path):
    notes = [
        {"b": 1, "x": 0, "y": 0, "c": 0, "d": 2, "a": 10},  # red left at lane 0
        {"b": 2, "x": 1, "y": 1, "c": 1, "d": 4, "a": 0},  # blue up-left at lane 1
        {"b": 3, "x": 3, "y": 2, "c": 0, "d": 7, "a": 0},  # red down-right at lane 3
        {"b": 4, "x": 2, "y": 0, "c": 1, "d": 0, "a": 0},
    ]  # blue up
    walls = [{"b": 1, "d": 1, "x": 0, "y": 0, "w": 2, "h": 5}, {"b": 2, "d": 1, "x": 1, "y": 2, "w": 1, "h": 3}]
    bm = load_beatmap(_tiny_v3(tmp_path, notes, walls))
    m = mirror(bm)
    assert m.notes.x.tolist() == [3, 2, 0, 1]
    assert m.notes.color.tolist() == [1, 0, 1, 0]
    assert m.notes.direction.tolist() == [3, 5, 6, 0]
    assert m.notes.angle.tolist() == [-10.0, 0.0, 0.0, 0.0]
    # walls: x → 3 − x − (w − 1): (x0, w2) → 2; (x1, w1) → 2
    assert m.walls.x.tolist() == [2, 2] and m.walls.w.tolist() == [2, 1]


# ---------------------------------------------------------------- errors name the file and field


def test_unknown_difficulty_and_characteristic_list_what_exists(real_data):
    folder = maps_dir(real_data) / "king-for-a-day"
    with pytest.raises(MapError) as e:
        load_beatmap(folder, "Easy")
    assert "Hard, Expert, ExpertPlus" in str(e.value) and e.value.file.endswith("info.dat")
    with pytest.raises(MapError, match="Standard"):
        load_beatmap(folder, None, "OneSaber")
    assert load_beatmap(maps_dir(real_data) / "journey", None, "OneSaber").difficulty == "ExpertPlus"
    assert load_beatmap(folder).difficulty == "ExpertPlus"  # None → hardest


def test_bad_files_raise_map_error_with_field(tmp_path):
    notes = [{"b": i, "x": 1, "y": 0, "c": 0, "d": 1} for i in range(20)]
    root = _tiny_v3(tmp_path, notes)
    d = json.loads((root / "E.dat").read_text())
    del d["colorNotes"][12]["b"]
    (root / "E.dat").write_text(json.dumps(d))
    with pytest.raises(MapError) as e:
        load_beatmap(root)
    assert e.value.field == "colorNotes[12].b" and e.value.file.endswith("E.dat") and "missing" in e.value.problem

    d["colorNotes"][12]["b"] = "12"
    (root / "E.dat").write_text(json.dumps(d))
    with pytest.raises(MapError, match="'12' \\(str\\)") as e:
        load_beatmap(root)
    assert e.value.field == "colorNotes[12].b"

    (root / "E.dat").write_text('{"version": "3.2.0",\n "colorNotes": [\n  {"b": 1,, }]}')
    with pytest.raises(MapError, match="line 3"):
        load_beatmap(root)

    (root / "E.dat").unlink()
    with pytest.raises(MapError, match="named by Info does not exist"):
        load_beatmap(root)


def test_v2_errors_and_v4_index_out_of_range(tmp_path):
    info = {
        "_version": "2.0.0",
        "_beatsPerMinute": 100,
        "_difficultyBeatmapSets": [
            {
                "_beatmapCharacteristicName": "Standard",
                "_difficultyBeatmaps": [
                    {
                        "_difficulty": "Hard",
                        "_beatmapFilename": "H.dat",
                        "_noteJumpMovementSpeed": 10,
                        "_noteJumpStartBeatOffset": 0,
                    }
                ],
            }
        ],
    }
    (tmp_path / "Info.dat").write_text(json.dumps(info))
    notes = [{"_time": 1, "_lineIndex": 0, "_lineLayer": 0, "_type": 0, "_cutDirection": 1}] * 3
    notes = [dict(n) for n in notes]
    notes[2]["_type"] = 5
    (tmp_path / "H.dat").write_text(json.dumps({"_version": "2.2.0", "_notes": notes}))
    with pytest.raises(MapError) as e:
        load_beatmap(tmp_path)
    assert e.value.field == "_notes[2]._type"
    notes[2]["_type"] = 3
    del notes[2]["_cutDirection"]  # bombs need no direction
    obstacles = [{"_time": 1, "_lineIndex": 0, "_type": 2, "_duration": 1, "_width": 1}]
    (tmp_path / "H.dat").write_text(json.dumps({"_version": "2.6.0", "_notes": notes, "_obstacles": obstacles}))
    with pytest.raises(MapError) as e:
        load_beatmap(tmp_path)
    assert e.value.field == "_obstacles[0]._lineLayer"
    obstacles[0].update(_lineLayer=1, _height=2)
    events = [{"_time": 0, "_type": 1, "_value": 3}, {"_time": 2, "_type": 100, "_value": 0, "_floatValue": 200}]
    (tmp_path / "H.dat").write_text(
        json.dumps({"_version": "2.6.0", "_notes": notes, "_obstacles": obstacles, "_events": events})
    )
    bm = load_beatmap(tmp_path)
    assert (len(bm.notes), len(bm.bombs), bm.walls.y.tolist(), bm.walls.h.tolist()) == (2, 1, [1], [2])
    # a type-100 event is a BPM change the game honours: beats 0-2 at 100 BPM, then 200 BPM
    assert bm.tempo.bpms.tolist() == [100.0, 200.0] and bm.tempo.to_seconds(3.0) == pytest.approx(1.2 + 0.3)
    events[1].pop("_floatValue")
    (tmp_path / "H.dat").write_text(json.dumps({"_version": "2.6.0", "_notes": notes, "_events": events}))
    with pytest.raises(MapError) as e:
        load_beatmap(tmp_path)
    assert e.value.field == "_events[1]._floatValue"


def test_v4_index_out_of_range(real_data, tmp_path):
    src = maps_dir(real_data) / "test-track-v4"
    for name in ("Info.dat", "AudioData.dat"):
        shutil.copy(src / name, tmp_path / name)
    d = json.loads((src / "ExpertPlusStandard.dat").read_text())
    d["colorNotes"][5]["i"] = 99
    (tmp_path / "ExpertPlusStandard.dat").write_text(json.dumps(d))
    with pytest.raises(MapError, match="out of range") as e:
        load_beatmap(tmp_path, "ExpertPlus")
    assert e.value.field == "colorNotes[5].i"


def test_v4_edge_cases_direction_none_and_arcs(real_data):
    folder = maps_dir(real_data) / "test-track-v4"
    # "Invalid Object (Note/Bomb)": colorNotes[2] → {x4 y−1 c1 d9}; 9 is the game's NoteCutDirection.None,
    # read as 8 (no arrow); the off-grid lane/layer are kept as written
    bm = load_beatmap(folder, "ExpertPlus", "Lightshow")
    assert bm.metadata["direction_none_notes"] == 1
    k = np.flatnonzero(bm.notes.beat == 5)[0]
    assert (bm.notes.x[k], bm.notes.y[k], bm.notes.direction[k]) == (4, -1, 8)
    assert (bm.bombs.x[0], bm.bombs.y[0]) == (-1, 3)
    # "Improper Arc": 20 arcs; arcs[0] {hb5 hi1 → x2 y0 c1} starts on colorNotes {b5, i1}: an arc head
    bm = load_beatmap(folder, "ExpertPlus", "NoArrows")
    assert len(bm.metadata["arcs"]) == 20
    k = np.flatnonzero(bm.notes.beat == 5)[0]
    assert bm.notes.kind[k] == KIND_ARC_HEAD


def test_arc_and_chain_heads_and_tails(tmp_path):
    notes = [
        {"b": 1, "x": 1, "y": 0, "c": 0, "d": 1, "a": 0},  # arc head (red)
        {"b": 2, "x": 1, "y": 0, "c": 1, "d": 1, "a": 0},  # same cell/time as nothing: plain blue
        {"b": 3, "x": 2, "y": 1, "c": 0, "d": 0, "a": 0},  # arc tail (red)
        {"b": 4, "x": 3, "y": 2, "c": 1, "d": 1, "a": 0},
    ]  # chain head (blue, down)
    root = _tiny_v3(
        tmp_path,
        notes,
        chains=[{"b": 4, "x": 3, "y": 2, "c": 1, "d": 1, "tb": 4.5, "tx": 3, "ty": 0, "sc": 3, "s": 0.5}],
    )
    d = json.loads((root / "E.dat").read_text())
    d["sliders"] = [
        {"b": 1, "c": 0, "x": 1, "y": 0, "d": 1, "mu": 1, "tb": 3, "tx": 2, "ty": 1, "tc": 0, "tmu": 1, "m": 0}
    ]
    (root / "E.dat").write_text(json.dumps(d))
    bm = load_beatmap(root)
    assert bm.notes.kind.tolist() == [
        KIND_ARC_HEAD,
        KIND_NORMAL,
        KIND_NORMAL,
        KIND_CHAIN_HEAD,
        KIND_CHAIN_LINK,
        KIND_CHAIN_LINK,
    ]
    assert bm.metadata["arc_tail_notes"] == [2]
    # 2 links at beats 4.25, 4.5; straight drop from y 2 to 0 (p1 = (3, 1)) with squish 0.5:
    # t = 0.25, 0.5 → y = 2·(1 − t) = 1.5, 1.0
    assert bm.notes.beat[4:].tolist() == [4.25, 4.5] and bm.notes.pos_y[4:] == pytest.approx([1.5, 1.0])
    assert bm.notes.y[4:].tolist() == [2, 1] and bm.notes.time[4] == pytest.approx(4.25 * 0.5)
    m = mirror(bm)  # the arc tail index follows the note through the mirror's re-sort
    assert m.notes.beat[m.metadata["arc_tail_notes"][0]] == 3
