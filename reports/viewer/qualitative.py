"""``psp report --traces`` / ``--viewer``: Q3's qualitative figure as a viewer page (``viewer-qualitative.html``
beside the report): an elite and a novice player's Robo-Saber rollouts (K) on one held-out map, the physics body
tracking the elite's (P) where the traces hold it, and the players' real plays of the map where they exist.

Takes the traces as ``psp.traces.exemplar_traces`` writes them (a dict of arrays, duck-typed: the reports layer
does not import psp's library): ``<who>_<kind>_poses`` (60 Hz, (F, 3, 7)), the players' ids (``elite``,
``novice``), skills and heights. TorchSaber judges each play on the map as it is shown.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from generator.beatmap.types import Beatmap
from generator.errors import TableError
from generator.replay.types import NoteEvents, Recording
from reports.viewer.page import write_viewer
from reports.viewer.payload import ViewerPlay

VIEWER_NAME = "viewer-qualitative.html"
RATE = 60.0
WHO = ("elite", "novice")
# shown in this order; (who, kind, what the label says)
PLAYS = (
    ("elite", "generated", "Robo-Saber rollout (K)"),
    ("elite", "tracked", "the physics body tracking it (P)"),
    ("novice", "generated", "Robo-Saber rollout (K)"),
    ("elite", "real", "real play"),
    ("novice", "real", "real play"),
)


def shown(traces: dict) -> list[tuple[str, str, str]]:
    """The (who, kind, words) of :data:`PLAYS` whose poses the traces hold, in the page's order."""
    return [p for p in PLAYS if f"{p[0]}_{p[1]}_poses" in traces]


def qualitative_plays(traces: dict) -> list[ViewerPlay]:
    """The traces' plays as viewer plays, labelled by player, id, skill and what each one is."""
    picks = shown(traces)
    if not any(kind == "generated" for _, kind, _ in picks):
        raise TableError(
            "the traces file holds no poses (written before the viewer could read them)",
            field="traces",
            hint="psp report --workspace WS --traces",
        )
    skill = np.asarray(traces.get("skill", [np.nan, np.nan]), float)
    height = np.asarray(traces.get("height", [np.nan, np.nan]), float)
    map_id = str(traces["map_id"])
    plays = []
    for who, kind, words in picks:
        i = WHO.index(who)
        poses = np.asarray(traces[f"{who}_{kind}_poses"], np.float64)
        rec = Recording(
            times=np.arange(len(poses)) / RATE,
            poses=poses,
            rate=RATE,
            height=float(height[i]),
            left_handed=False,
            events=NoteEvents.empty(),
            source=f"{kind}:{traces[who]}:{map_id}",
        )
        plays.append(ViewerPlay(f"{who} {traces[who]} (skill {skill[i]:.2f}): {words}", rec))
    return plays


def qualitative_links(traces: dict, name: str = VIEWER_NAME) -> dict[str, str]:
    """Addresses (relative to the report) of the page's two views: ``side``, the elite's and the novice's rollouts
    side by side; ``overlay``, the elite's rollout and the physics body tracking it overlaid (where P exists)."""
    order = [(who, kind) for who, kind, _ in shown(traces)]
    links = {}
    if ("elite", "generated") in order and ("novice", "generated") in order:
        links["side"] = (
            f"{name}#play={order.index(('elite', 'generated'))}&compare={order.index(('novice', 'generated'))}&side"
        )
    if ("elite", "generated") in order and ("elite", "tracked") in order:
        links["overlay"] = (
            f"{name}#play={order.index(('elite', 'generated'))}&compare={order.index(('elite', 'tracked'))}"
        )
    return links


def viewer_path(report_paths: dict[str, Path]) -> Path:
    """The page beside a report: ``viewer-qualitative.html`` in the first format's folder."""
    return next(iter(report_paths.values())).with_name(VIEWER_NAME)


def write_qualitative_viewer(traces: dict, beatmap: Callable[[dict], Beatmap], report_paths: dict[str, Path]) -> Path:
    """Write the page of the traces' plays on their map (``beatmap(traces)`` loads it, once the traces are known to
    hold plays) beside the report; returns its path."""
    plays = qualitative_plays(traces)
    return write_viewer(viewer_path(report_paths), beatmap(traces), plays)
