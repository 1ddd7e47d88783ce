"""A playtest report for a map's designer (``psp playtest``): how a panel of simulated players across the
population's skill does on one map. Takes the plain tables of ``psp.playtest.PlaytestData`` (duck-typed: the
reports layer does not import psp's library) and returns a report tree for the HTML and PDF renderers.
"""

from __future__ import annotations

import datetime as _dt
import platform

import numpy as np
import pandas as pd

from generator.rollout.selection import selection_words
from reports.figures.style import GREY, PALETTE, SCORE_UNIT, figure_box, new_figure
from reports.tree import Area, FigureBlock, Link, Note, Paragraph, Report, Section, Table

# cut directions as the map format numbers them (0-8)
DIRECTIONS = ("up", "down", "left", "right", "up-left", "up-right", "down-left", "down-right", "any (dot)")
GRID = (4, 3)  # lanes × layers of the note grid


def band_table(panel: pd.DataFrame) -> pd.DataFrame:
    g = panel.groupby(["band", "band_label"], sort=True)
    out = g.agg(
        agents=("player_id", "size"),
        mean_score=("score", "mean"),
        min_score=("score", "min"),
        max_score=("score", "max"),
        bombs_hit=("bombs_hit", "mean"),
        walls_hit=("walls_hit", "mean"),
    )
    return out.reset_index().drop(columns="band").rename(columns={"band_label": "skill band"})


def failure_timeline(notes: pd.DataFrame, duration: float) -> tuple[np.ndarray, dict[int, np.ndarray]]:
    """(second edges, band → mean failures per agent in each second of song)."""
    edges = np.arange(0, np.ceil(max(duration, notes["time"].max() if len(notes) else 0)) + 1)
    out = {}
    for band, g in notes.groupby("band"):
        agents = g["player_id"].nunique()
        counts, _ = np.histogram(g.loc[g["failed"], "time"], bins=edges)
        out[int(band)] = counts / max(agents, 1)
    return edges, out


def peak_second(notes: pd.DataFrame, duration: float) -> int:
    """The second of song with the most failures per agent over the whole panel."""
    edges = np.arange(0, np.ceil(max(duration, notes["time"].max() if len(notes) else 0)) + 1)
    counts, _ = np.histogram(notes.loc[notes["failed"], "time"], bins=edges)
    return int(np.argmax(counts))


def _scores_figure(panel: pd.DataFrame):
    fig, ax = new_figure(6.4, 3.2)
    bands = sorted(panel["band"].unique())
    data = [panel.loc[panel["band"] == b, "score"].to_numpy() for b in bands]
    ax.boxplot(data, positions=range(len(bands)), widths=0.5, showfliers=False)
    rng = np.random.default_rng(0)  # jitter only: the points' positions carry no data
    for i, d in enumerate(data):
        ax.scatter(i + rng.uniform(-0.15, 0.15, len(d)), d, s=14, color=PALETTE[i % len(PALETTE)], zorder=3)
    ax.set_xticks(range(len(bands)))
    ax.set_xticklabels([panel.loc[panel["band"] == b, "band_label"].iloc[0] for b in bands], fontsize=7)
    ax.set_ylabel(SCORE_UNIT)
    return fig


def _timeline_figure(notes: pd.DataFrame, note_times: np.ndarray, duration: float, labels: dict):
    fig, (ax, axd) = new_figure(6.8, 4.2, nrows=2, sharex=True, gridspec_kw={"height_ratios": [2, 1]})
    edges, per_band = failure_timeline(notes, duration)
    centres = edges[:-1] + 0.5
    for i, (band, y) in enumerate(sorted(per_band.items())):
        ax.plot(centres, y, color=PALETTE[i % len(PALETTE)], lw=1.2, label=labels[band])
    ax.set_ylabel("failures per agent\n(misses + bad cuts)")
    ax.legend(loc="upper left", fontsize=7)
    density, _ = np.histogram(note_times, bins=edges)
    axd.bar(centres, density, width=1.0, color=GREY)
    axd.set_ylabel("notes / s")
    axd.set_xlabel("song time (s)")
    return fig


def cell_rates(notes: pd.DataFrame) -> np.ndarray:
    """(layers, lanes) share of agent-notes in each grid cell that failed (NaN: no note there)."""
    lanes, layers = GRID
    ok = notes["x"].between(0, lanes - 1) & notes["y"].between(0, layers - 1)
    g = notes[ok].groupby(["y", "x"])["failed"].mean()
    out = np.full((layers, lanes), np.nan)
    for (y, x), v in g.items():
        out[int(y), int(x)] = v
    return out


def _cells_figure(notes: pd.DataFrame):
    fig, (ax, axb) = new_figure(7.2, 3.0, ncols=2, gridspec_kw={"width_ratios": [1, 1.3]})
    rates = cell_rates(notes)
    im = ax.imshow(
        rates,
        origin="lower",
        cmap="Oranges",
        vmin=0,
        vmax=max(0.05, np.nanmax(rates) if np.isfinite(rates).any() else 1),
    )
    for (y, x), v in np.ndenumerate(rates):
        ax.text(x, y, "–" if np.isnan(v) else f"{v:.0%}", ha="center", va="center", fontsize=8)
    ax.set_xticks(range(GRID[0]))
    ax.set_yticks(range(GRID[1]))
    ax.set_xlabel("lane (0 = left)")
    ax.set_ylabel("layer (0 = bottom)")
    ax.grid(False)
    fig.colorbar(im, ax=ax, shrink=0.8, label="failed share")
    by_dir = notes.groupby("direction")["failed"].mean().reindex(range(len(DIRECTIONS)))
    axb.bar(range(len(DIRECTIONS)), by_dir.fillna(0).to_numpy(), color=PALETTE[0])
    axb.set_xticks(range(len(DIRECTIONS)))
    axb.set_xticklabels(DIRECTIONS, rotation=45, ha="right", fontsize=7)
    axb.set_ylabel("failed share")
    return fig


SPIKES = 10  # at most this many failure spikes of the failures figure link to the viewer
SPIKE_WIDTH = 0.015  # a spike's clickable area is at least this wide: figure fraction, ~13 px at FIGURE_DPI


def _viewer_href(viewer: str, second: int) -> str:
    """The viewer page playing from a second before ``second`` of song, so that its failures play in."""
    return f"{viewer}#t={max(0, second - 1)}&autoplay"


def _viewer_link(viewer: str, top: int) -> list:
    """Where to watch the failures (psp playtest --viewer writes the page beside the report)."""
    if not viewer:
        return []
    busiest = _viewer_href(viewer, top)
    return [
        Link(
            f"Watch the weakest, middle and strongest agents play it: open {viewer} beside this report "
            f"(an offline 3D replay viewer; its timeline marks each agent's failures, click one to jump "
            f"there). The busiest second: {busiest}. In the HTML report, click a spike of the failures "
            f"figure above to watch it there.",
            links=[(viewer, viewer), (busiest, busiest)],
        )
    ]


def _timeline_block(data, labels: dict) -> FigureBlock:
    """The failures-over-time figure; with a viewer page beside the report, its spikes link there."""
    fig = _timeline_figure(data.notes, data.note_times, data.duration, labels)
    return FigureBlock(
        "Failures (misses and bad cuts) per second of song per skill band, mean per agent; note density below.",
        fig,
        key="timeline",
        areas=_spike_areas(fig, data.notes, data.duration, getattr(data, "viewer", "")),
    )


def _spike_areas(fig, notes: pd.DataFrame, duration: float, viewer: str) -> list[Area]:
    """The failures figure's spikes as links to the viewer at their time (none without a viewer). A spike is one
    of the busiest seconds of song (all agents' failures, as ``peak_second`` counts them; busiest first, ties
    earliest), at most SPIKES, skipping a second whose area would overlap a busier one's; a second without
    failures is none. Its area spans the second, widened to SPIKE_WIDTH, over the failures axes' full height.
    Lays the figure out and freezes that layout, so that the areas stay where the PNG export draws the axes."""
    if not viewer:
        return []
    ax = fig.axes[0]
    fig.draw_without_rendering()
    fig.set_layout_engine("none")
    edges, _ = failure_timeline(notes, duration)
    counts, _ = np.histogram(notes.loc[notes["failed"], "time"], bins=edges)
    agents = max(notes["player_id"].nunique(), 1)
    areas: list[Area] = []
    for s in np.argsort(-counts, kind="stable"):
        if counts[s] == 0 or len(areas) == SPIKES:
            break
        box = _widened(figure_box(ax, edges[s], edges[s + 1]), SPIKE_WIDTH)
        if not any(box[0] < a.box[2] and a.box[0] < box[2] for a in areas):
            title = f"{s}-{s + 1} s: {counts[s] / agents:.1f} failures per agent; watch it in the viewer"
            areas.append(Area(box, _viewer_href(viewer, int(s)), title))
    return areas


def _widened(box: tuple[float, float, float, float], width: float) -> tuple[float, float, float, float]:
    """``box`` at least ``width`` wide, about the same centre: a one-second bin of a long song is a few pixels."""
    left, top, right, bottom = box
    half = max(right - left, width) / 2
    return (max(0.0, (left + right) / 2 - half), top, min(1.0, (left + right) / 2 + half), bottom)


def _percentile_blocks(pct: dict) -> list:
    if not pct or not pct.get("maps"):
        return [Note("The workspace has no maps of this difficulty to compare with (WS/world/maps.csv).")]
    blocks = []
    if "harder_than" in pct:
        blocks.append(
            Paragraph(
                f"Harder than {pct['harder_than']:.0%} of the workspace's {pct['scored_maps']} "
                f"{pct['difficulty']} maps with human scores: the panel's mean simulated score "
                f"against each map's mean human score (those maps' players chose them, so "
                f"this compares against the population that plays {pct['difficulty']})."
            )
        )
    if "denser_than" in pct:
        blocks.append(
            Paragraph(
                f"Denser than {pct['denser_than']:.0%} of the workspace's {pct['maps']} "
                f"{pct['difficulty']} maps (notes per second)."
            )
        )
    return blocks


def playtest_report(data, now: _dt.datetime | None = None) -> Report:
    """The designer's report of one playtest (``psp.playtest.PlaytestData``)."""
    panel, notes = data.panel, data.notes
    labels = dict(zip(panel["band"], panel["band_label"]))
    fails = notes.groupby("player_id")["failed"].sum()
    summary = [
        Paragraph(
            f"{len(panel)} simulated players spanning the population's skill played {data.title} "
            f"({data.duration:.0f} s, {len(data.note_times)} notes, {data.n_bombs} bombs, "
            f"{data.n_walls} walls). Mean score {panel['score'].mean():.3f}; "
            f"{fails.mean():.1f} failed notes per player."
        ),
        *_percentile_blocks(data.percentile),
    ]
    sections = [_scores_section(panel), _failures_section(data, labels)]
    return Report(
        f"psp playtest: {data.title}",
        "simulated players of the workspace's population",
        summary,
        sections,
        _provenance(data, now),
        summary_title="At a glance",
        page_per_section=False,
    )


def _scores_section(panel: pd.DataFrame) -> Section:
    """Scores per skill band: the box plot and the per-band table."""
    return Section(
        "Predicted scores per skill band",
        [
            FigureBlock(
                "Each simulated player's score by skill band (box: quartiles; bands are quarters of the "
                "population by mean human score).",
                _scores_figure(panel),
                key="scores",
            ),
            Table(
                "Per skill band: agents, scores, and bombs / walls hit per agent.",
                band_table(panel),
                {
                    "mean_score": ".3f",
                    "min_score": ".3f",
                    "max_score": ".3f",
                    "bombs_hit": ".2f",
                    "walls_hit": ".2f",
                },
                key="bands",
            ),
        ],
        key="scores",
    )


def _failures_section(data, labels: dict) -> Section:
    """Where players fail: failures over the song per band, the worst seconds, and per grid cell and direction."""
    notes = data.notes
    worst = failure_timeline(notes, data.duration)
    peak = {labels[b]: float(np.argmax(y)) for b, y in worst[1].items() if len(y)}
    top = peak_second(notes, data.duration)
    return Section(
        "Where players fail",
        [
            _timeline_block(data, labels),
            Paragraph(
                f"Most failures, all agents: {top}-{top + 1} s. Per band: "
                + "; ".join(f"{k}: {v:.0f}-{v + 1:.0f} s" for k, v in peak.items())
                + "."
            ),
            *_viewer_link(getattr(data, "viewer", ""), top),
            FigureBlock(
                "Share of notes failed per grid cell (4 lanes × 3 layers) and per cut direction, all agents.",
                _cells_figure(notes),
                key="cells",
            ),
        ],
        key="failures",
    )


def _provenance(data, now: _dt.datetime | None) -> dict[str, str]:
    """The report's provenance table: when, which map, the panel and the candidate rule its rollouts used."""
    panel = data.panel
    prov = {
        "generated (UTC)": (now or _dt.datetime.now(_dt.UTC)).strftime("%Y-%m-%d %H:%M:%S"),
        "map": data.map_id,
        "difficulty": data.difficulty,
        "agents": str(len(panel)),
        "panel": ", ".join(panel["player_id"].astype(str)),
    }
    if getattr(data, "motion", "model") == "world":
        prov["motion"] = "the world's own motion model (true traits, fresh draws), not the learned player model"
    elif getattr(data, "selection", None):
        prov["candidates"] = f"{selection_words(data.selection, data.n_traj)} a chunk (5 exemplars)"
    prov["seconds"] = f"{data.seconds:.1f}"
    prov["python / numpy"] = f"{platform.python_version()} / {np.__version__}"
    return prov
