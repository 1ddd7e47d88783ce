"""Fuzzing ``psp ingest --scores`` (issue 24, item 7): random score tables raise only psp's errors.

Hypothesis writes score tables — header spellings, delimiters (, ; tab |), encodings (UTF-8 with and without a
BOM, UTF-16, Latin-1), good cells beside bad ones (text, empty, NaN, ±inf, 1e309, out of range), ids holding
delimiters, quotes and line breaks, rows with a field too many or too few, blank lines, a NUL byte — and runs the
whole ingest on each. Every example must either write a workspace that psp's own reader accepts (scores in
[0, 1], one row per play, no more plays than rows) or raise a ``generator.errors.PspError`` subclass and leave
nothing behind (no workspace, no staging folder). The default run has ``SMOKE_EXAMPLES`` tables; the slow test
(``-m slow``) runs ``SLOW_EXAMPLES``. Derandomised with no example database, so every run sees the same tables.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, event, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402
from leaderboard_fixtures import write_map, zip_map  # noqa: E402

from generator.errors import PspError  # noqa: E402
from psp.leaderboard.ingest import LeaderboardRequest, ingest_leaderboard  # noqa: E402
from psp.tables import load_scores  # noqa: E402
from psp.workspace import Workspace  # noqa: E402

SLOW_EXAMPLES = 1000
SMOKE_EXAMPLES = int(os.environ.get("PSP_FUZZ_SMOKE", "200"))

# spellings of each column; the last is not one psp reads (drawn one time in ten)
HEADERS = {
    "player_id": ["player_id", "playerId", "Player ID", "PLAYER-ID", "player"],
    "map_id": ["map_id", "mapId", "Map_ID", "map"],
    "score": ["score", "accuracy", "Accuracy", "acc", "base_score", "baseScore", "points"],
    "difficulty": ["difficulty", "Difficulty", "diff"],
}
GOOD_CELLS = {
    "player_id": st.sampled_from(["a", "b", "c", "player one", "p-9"]),
    "map_id": st.sampled_from(["alpha", "beta", "gamma", "nowhere"]),
    "score": st.one_of(
        st.floats(0, 1).map(repr), st.floats(0, 100).map(lambda v: f"{v:.2f}"), st.integers(0, 5000).map(str)
    ),
    "difficulty": st.sampled_from(["Hard", "easy", "Expert", "ExpertPlus", "Expert+"]),
}
BAD_CELLS = st.sampled_from(
    [
        "",
        "nan",
        "NaN",
        "inf",
        "-inf",
        "1e309",
        "-0.5",
        "1.5",
        "101",
        "abc",
        "0,95",
        '"',
        "a\nb",
        "x;y",
        "\ttab",
        " ",
        "Insane",
        "\x00",
        "é",
        "1_0",
        "+.5",
    ]
)
ENCODINGS = ["utf-8", "utf-8-sig", "utf-16", "latin-1"]


@pytest.fixture(scope="module")
def maps(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("fuzzmaps")
    write_map(root / "alpha", {"Hard": 20})
    zip_map(write_map(root.parent / "fuzz-beta-src" / "beta", {"Hard": 30}), root / "beta.zip")
    write_map(root / "gamma", {"Easy": 16, "Expert": 40})
    return root


SKIPPABLE = st.sampled_from(["inf", "-inf", "1e309", "-0.5", "1.5", "101", "5001", "-0"])  # skipped, not errors


@st.composite
def tables(draw) -> tuple[bytes, int]:
    """(file bytes, data rows). Half the tables are wild (any header, any cell, ragged rows); half are well
    formed with skippable rows only (out-of-range scores, unknown maps, duplicates), so the ingest's success
    path is fuzzed as hard as its refusals."""
    wild = draw(st.booleans())
    cols = ["player_id", "map_id", "score"] + (["difficulty"] if draw(st.booleans()) else [])
    if wild and draw(st.integers(0, 9)) == 0:
        cols.remove(draw(st.sampled_from(cols)))  # a missing column now and then
    header = [
        draw(st.sampled_from(HEADERS[c][:-1])) if not wild or draw(st.integers(0, 9)) else HEADERS[c][-1] for c in cols
    ]
    delim = draw(st.sampled_from([",", ";", "\t", "|"]))
    n = draw(st.integers(0 if wild else 1, 8))
    maps = GOOD_CELLS["map_id"] if wild or "difficulty" in cols else st.sampled_from(["alpha", "beta", "nowhere"])
    lines = []
    for _ in range(n):
        cells = []
        for c in cols:
            if draw(st.integers(0, 9)) == 0:
                cells.append(draw(BAD_CELLS if wild else SKIPPABLE if c == "score" else GOOD_CELLS[c]))
            else:
                cells.append(draw(maps if c == "map_id" else GOOD_CELLS[c]))
        if wild and draw(st.integers(0, 12)) == 0:
            cells.append("extra")
        if wild and draw(st.integers(0, 12)) == 0 and cells:
            cells.pop()
        quote = draw(st.booleans())
        lines.append(delim.join(f'"{c}"' if quote and '"' not in c else c for c in cells))
        if draw(st.integers(0, 10)) == 0:
            lines.append("")
    eol = draw(st.sampled_from(["\n", "\r\n"]))
    text = eol.join([delim.join(header)] + lines) + (eol if draw(st.booleans()) else "")
    enc = draw(st.sampled_from(ENCODINGS if wild else ENCODINGS[:3]))
    return text.encode(enc, errors="replace"), n


def _one(maps: Path, tmp: Path, data: bytes, n_rows: int) -> None:
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    scores = tmp / "scores.csv"
    scores.write_bytes(data)
    out = tmp / "ws"
    try:
        res = ingest_leaderboard(LeaderboardRequest(scores, [maps], out))
    except PspError as exc:
        event(f"refused: {type(exc).__name__}")
        assert not out.exists()
        assert [p.name for p in tmp.iterdir()] == ["scores.csv"]  # nothing half-written
        return
    event("ingested")
    table = load_scores(Workspace.at(out).human_csv)  # psp's own reader accepts it
    f = table.frame
    assert len(f) == res.summary["plays"] <= n_rows
    assert f["score"].between(0, 1).all() and not f.duplicated(["player_id", "map_id"]).any()
    assert Workspace.at(out).manifest.is_file()


def _settings(n: int):
    return settings(
        max_examples=n, deadline=None, derandomize=True, database=None, suppress_health_check=list(HealthCheck)
    )


@pytest.fixture(scope="module")
def scratch(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("fuzzcase") / "case"


@_settings(SMOKE_EXAMPLES)
@given(case=tables())
def test_fuzz_score_tables(maps, scratch, case):
    _one(maps, scratch, *case)


@pytest.mark.slow
@_settings(SLOW_EXAMPLES)
@given(case=tables())
def test_fuzz_score_tables_slow(maps, scratch, case):
    _one(maps, scratch, *case)
