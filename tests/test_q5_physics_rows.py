"""P.csv carries what Q5 reads: the original motion's TorchSaber score and good cuts beside the tracked one, and
each plan kind's latest rows are kept apart (the control), on a mini world's stored plays."""

from __future__ import annotations

import pandas as pd
from conftest import copy_world

from psp.cli import main
from psp.playermodel import workspace_split
from psp.report_files import plan_rows_path
from psp.workspace import Workspace

PAIR = ["player_id", "map_id"]


def test_p_rows_record_the_original_and_the_good_cuts_kept(mini_world, tmp_path):
    root = copy_world(mini_world, tmp_path / "ws")
    ws = Workspace.at(root)
    workspace_split(ws)
    assert (
        main(
            [
                "generate",
                "--workspace",
                str(root),
                "--synthetic",
                "P",
                "--from",
                "human",
                "--physics",
                "pairs",
                "--grid",
                "R",
                "--max-jobs",
                "2",
                "--shard-size",
                "2",
                "--workers",
                "1",
                "--quiet",
            ]
        )
        == 0
    )
    p = pd.read_csv(ws.synthetic_csv("P"), dtype={"player_id": str, "map_id": str})
    assert {"orig_score", "good_orig", "good_kept"} <= set(p.columns) and len(p) == 2
    assert (p["good_kept"] <= p["good_orig"]).all() and (p["good_orig"] > 0).all()
    # a stored world play's TorchSaber score is its human score: the original here is that play
    human = pd.read_csv(ws.human_csv, dtype={"player_id": str, "map_id": str})
    both = p.merge(human[PAIR + ["score"]], on=PAIR, suffixes=("", "_human"))
    assert len(both) == 2
    assert (both["orig_score"] - both["score_human"]).abs().max() < 1e-4
    kept = pd.read_csv(plan_rows_path(ws, "human", "pairs"), dtype={"player_id": str, "map_id": str})
    pd.testing.assert_frame_equal(kept, p)
