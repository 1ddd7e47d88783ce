"""``psp playtest --viewer``: the weakest, middle and strongest agents' plays of a playtest in one viewer page.

Takes ``psp.playtest.PlaytestData`` duck-typed (the reports layer does not import psp's library): its panel
(player_id, skill, height, score), the map as played (``beatmap``) and each agent's rollout
(``trajectories``: player_id → (times, poses) at 60 Hz). TorchSaber rescores the three plays as
``psp.playtest`` did (the player's height, the map's jump distance).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from generator.errors import TableError
from generator.replay.types import NoteEvents, Recording
from reports.viewer.page import write_viewer
from reports.viewer.payload import ViewerPlay

PICKS = ("weakest", "middle", "strongest")


def picked_agents(panel) -> list[tuple[str, str]]:
    """(name, player_id) of the weakest, middle and strongest agents by skill (fewer when the panel is smaller)."""
    order = panel.sort_values(["skill", "player_id"]).reset_index(drop=True)
    idx = {"weakest": 0, "middle": (len(order) - 1) // 2, "strongest": len(order) - 1}
    seen, out = set(), []
    for name in PICKS:
        pid = str(order.loc[idx[name], "player_id"])
        if pid not in seen:
            seen.add(pid)
            out.append((name, pid))
    return out


def playtest_plays(data) -> list[ViewerPlay]:
    """The picked agents' rollouts as viewer plays, labelled by pick, id, skill and score."""
    if data.beatmap is None or not data.trajectories:
        raise TableError("this playtest kept no trajectories to show", field="--viewer")
    panel = data.panel.set_index(data.panel["player_id"].astype(str))
    plays = []
    for name, pid in picked_agents(data.panel):
        if pid not in data.trajectories:
            raise TableError(f"no trajectory for agent {pid!r}", field="--viewer")
        times, poses = data.trajectories[pid]
        row = panel.loc[pid]
        rec = Recording(
            times=np.asarray(times, np.float64),
            poses=np.asarray(poses, np.float64),
            rate=60.0,
            height=float(row["height"]),
            left_handed=False,
            events=NoteEvents.empty(),
            source=f"agent:{pid}:{data.map_id}",
        )
        plays.append(
            ViewerPlay(f"{name}: {pid} (skill {float(row['skill']):.2f}, score {float(row['score']):.3f})", rec)
        )
    return plays


def viewer_path(report_paths: dict[str, Path]) -> Path:
    """The viewer page beside a report: ``<report stem>-viewer.html``."""
    base = next(iter(report_paths.values()))
    return base.with_name(f"{base.stem}-viewer.html")


def write_playtest_viewer(data, report_paths: dict[str, Path]) -> Path:
    """Write the viewer of the weakest, middle and strongest agents beside the report; returns its path."""
    return write_viewer(viewer_path(report_paths), data.beatmap, playtest_plays(data))
