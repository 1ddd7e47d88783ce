"""End-to-end reports on made-up workspaces: HTML (checked in headless Chromium), PDF (pypdf, pdftoppm),
partial workspaces, escaping, atomic writes and the one-player report."""

from __future__ import annotations

import re
import shutil
import subprocess

import pandas as pd
import pytest

from generator.errors import TableError, WorkspaceError
from psp import __version__
from reports import build
from reports.describe import describe
from reports.inputs import load_inputs
from reports.render.browser import Chromium, find_chromium
from reports.sample import write_sample_workspace
from reports.structure import structure
from reports.tree import FigureBlock

SMALL = dict(n_players=16, n_maps=12, embeds=(2, 4, 8), seeds=(0, 1))
NAME = "ws <b>&x</b>"  # user-controlled text that must be escaped in HTML


@pytest.fixture(scope="module")
def full(tmp_path_factory):
    root = write_sample_workspace(tmp_path_factory.mktemp("full") / NAME, seed=3, **SMALL)
    inp = load_inputs(root)
    tree = structure(describe(inp, n_boot=40), inp)
    paths = build.write_tree(tree, build.output_paths(root / "report", ("html", "pdf"), None))
    return root, tree, paths


def _figures(tree) -> list[FigureBlock]:
    blocks = list(tree.summary) + [b for s in tree.sections for b in s.blocks]
    return [b for b in blocks if isinstance(b, FigureBlock)]


def test_html_is_self_contained_and_complete(full):
    root, tree, paths = full
    html = paths["html"].read_text()
    refs = re.findall(r'(?:src|href)="([^"]*)"', html)
    assert refs and all(r.startswith(("data:", "#")) for r in refs), [r[:40] for r in refs if not r.startswith("data")]
    assert "<link" not in html and "@import" not in html
    assert html.count("<img ") == len(_figures(tree)) >= 7
    keys = {b.key for b in _figures(tree)}
    assert {"density", "residuals", "sweep", "scores", "percentiles", "selection", "calibration"} <= keys
    first_section = html.index('id="accuracy"')
    assert html.index('id="summary"') < first_section and "player_sim:K" in html[:first_section]
    assert re.search(r"(slightly|clearly|much) worse than player_sim:K", html) and f"<td>{__version__}</td>" in html
    assert tree.summary[1].key == "summary" and "player_sim:oracle" not in tree.summary[1].frame["verdict"].str.cat()
    assert "reports.sample" in html  # manifest recorded


def test_html_escapes_user_text(full):
    html = full[2]["html"].read_text()
    assert "<b>&x</b>" not in html
    assert "&lt;b&gt;&amp;x&lt;/b&gt;" in html


@pytest.mark.skipif(
    find_chromium() is None, reason="headless Chromium not installed (apt-get install chromium); .ci/run installs it"
)
def test_html_renders_in_headless_chromium(full):
    _, tree, paths = full
    with Chromium() as browser:
        page = browser.check(paths["html"])
        assert page.console_errors == []
        assert len(page.images) == len(_figures(tree))
        assert all(img["complete"] and img["naturalWidth"] > 0 and img["naturalHeight"] > 0 for img in page.images), (
            page.images
        )
        # the tables sort on click: MSE column of the summary, descending after two clicks
        order = browser.evaluate("""(() => {
            const t = document.querySelector('table[data-key="summary"]');
            const th = t.querySelectorAll('thead th')[1];
            th.click(); th.click();
            return Array.from(t.tBodies[0].rows).map(r => parseFloat(r.cells[1].dataset.sort));
        })()""")
        assert order == sorted(order, reverse=True) and len(order) == len(tree.summary[1].frame)


def test_pdf_has_pages_and_text(full):
    from pypdf import PdfReader

    _, tree, paths = full
    reader = PdfReader(str(paths["pdf"]))
    assert len(reader.pages) >= 2 + len(tree.sections)  # title page, a page per section, provenance
    first = reader.pages[0].extract_text()
    assert "psp evaluation report" in first and "Summary" in first and "player_sim:K" in first
    text = "\n".join(p.extract_text() for p in reader.pages)
    for s in tree.sections:
        assert s.title.split("?")[0][:30] in text
    assert "Provenance" in text and __version__ in text
    assert reader.metadata.title.startswith("psp evaluation report")


@pytest.mark.skipif(shutil.which("pdftoppm") is None, reason="pdftoppm not installed (apt-get install poppler-utils)")
def test_pdf_first_page_rasterises(full, tmp_path):
    from PIL import Image

    subprocess.run(
        ["pdftoppm", "-r", "40", "-png", "-f", "1", "-l", "1", str(full[2]["pdf"]), str(tmp_path / "p")],
        check=True,
        timeout=60,
    )
    png = next(tmp_path.glob("p*.png"))
    lo, hi = Image.open(png).convert("L").getextrema()
    assert lo < 100 and hi > 200  # dark text on a white page


def test_partial_workspace_reports_what_exists(tmp_path):
    root = write_sample_workspace(tmp_path / "ws", fit=False, synthetic=False, **SMALL)
    paths = build.write_report(root, n_boot=20)
    html = paths["html"].read_text()
    assert "No fit results yet" in html
    assert html.count("<img ") == 1  # the human score distribution; nothing drawn empty
    assert "Robo-Saber figures omitted" in html and "No fit predictions" in html
    assert paths["pdf"].stat().st_size > 1000


def test_empty_workspace_and_missing_workspace(tmp_path):
    (tmp_path / "empty").mkdir()
    with pytest.raises(WorkspaceError, match="not a psp workspace"):
        build.write_report(tmp_path / "empty", formats="html")
    assert not any((tmp_path / "empty").iterdir())  # nothing written
    (tmp_path / "bare" / "splits").mkdir(parents=True)  # a workspace holding little
    html = build.write_report(tmp_path / "bare", formats="html")["html"].read_text()
    assert "No manifest.json" in html and "<img " not in html
    with pytest.raises(WorkspaceError, match="does not exist"):
        build.write_report(tmp_path / "missing")
    with pytest.raises(WorkspaceError, match="formats"):
        build.write_report(tmp_path / "bare", formats="docx")


def test_malformed_predictions_name_the_column(tmp_path):
    root = write_sample_workspace(tmp_path / "ws", synthetic=False, **SMALL)
    pred = pd.read_csv(root / "fit" / "predictions.csv").drop(columns=["y_pred"])
    pred.to_csv(root / "fit" / "predictions.csv", index=False)
    with pytest.raises(TableError) as exc:
        load_inputs(root)
    assert exc.value.field == "y_pred" and "predictions.csv" in exc.value.file


def test_failed_render_leaves_previous_file(tmp_path, monkeypatch):
    root = write_sample_workspace(tmp_path / "ws", fit=False, synthetic=False, **SMALL)
    out = root / "report" / "report.pdf"
    out.parent.mkdir(parents=True)
    out.write_bytes(b"old")

    def boom(report, path):
        path.write_bytes(b"partial")
        raise RuntimeError("disk full")

    monkeypatch.setattr(build, "render_pdf", boom)
    with pytest.raises(RuntimeError):
        build.write_report(root, formats="pdf")
    assert out.read_bytes() == b"old" and not list(out.parent.glob(".*.tmp"))


def test_player_report(tmp_path):
    root = write_sample_workspace(tmp_path / "ws", **SMALL)
    who = pd.read_csv(root / "splits" / "paper" / "test.csv", dtype=str)["player_id"].iloc[0]  # has K rows
    recs = pd.DataFrame(
        {"map_id": ["m0001", "m0002"], "y_pred": [0.71, 0.64], "y_std": [0.03, 0.05], "p_band": [0.8, 0.6]}
    )
    paths = build.write_player_report(root, who, band=(0.6, 0.8), recommendations=recs)
    assert paths["html"].name == f"player-{who}.html"
    html = paths["html"].read_text()
    assert "m0002" in html and "0.640" in html and "Requested band" in html
    assert "Mean agent − real score" in html and html.count("<img ") == 2
    assert "oracle" not in html.split('id="agent"')[1].split("</section>")[0]  # the diagnostic is no agent
    fallback = build.write_player_report(root, who, formats="html", out=tmp_path / "fb.html")
    assert "held-out" in fallback["html"].read_text()
    with pytest.raises(WorkspaceError, match="unknown player"):
        build.write_player_report(root, "nobody")


def test_player_report_names_the_selection_its_rows_use(tmp_path):
    """The agent figure's caption names the selection of the rows it shows: skill-matched where K has skill
    rows (psp's prediction rows), best of 32 otherwise."""
    from reports.player import main_rule_words

    root = write_sample_workspace(tmp_path / "ws", **SMALL)
    who = pd.read_csv(root / "splits" / "paper" / "test.csv", dtype=str)["player_id"].iloc[0]
    k_path = root / "synthetic" / "K.csv"
    k = pd.read_csv(k_path, dtype={"player_id": str, "map_id": str})
    agent = build.write_player_report(root, who, formats="html")["html"].read_text().split('id="agent"')[1]
    assert "best of 32 candidates" in agent.split("</section>")[0]
    pd.concat([k, k[k["selection"] == "best"].assign(selection="skill")]).to_csv(k_path, index=False)
    agent = build.write_player_report(root, who, formats="html")["html"].read_text().split('id="agent"')[1]
    assert "skill-matched of 32 candidates" in agent.split("</section>")[0]
    assert "best of 32" not in agent.split("</section>")[0]
    mixed = {"K": k.assign(selection="skill"), "V": k}
    assert main_rule_words(mixed) == "skill-matched of 32 (K), best of 32 (V)"


def test_player_report_calls_psp_recommend(tmp_path, monkeypatch):
    import types

    root = write_sample_workspace(tmp_path / "ws", **SMALL)
    (root / "fit" / "recommender").mkdir()
    seen = {}

    def recommend(model_or_dir, player_id, top=10, band=None):
        seen.update(source=model_or_dir, player=player_id, top=top, band=band)
        return pd.DataFrame(
            {
                "map_id": ["m0001", "m0002", "m0003"],
                "y_pred": [0.95, 0.7, 0.65],
                "y_std": [0.01, 0.02, 0.02],
                "p_band": [0.1, 0.9, 0.7],
            }
        )

    monkeypatch.setitem(__import__("sys").modules, "psp.recommend", types.SimpleNamespace(recommend=recommend))
    import psp

    monkeypatch.setattr(psp, "recommend", __import__("sys").modules["psp.recommend"], raising=False)
    html = build.write_player_report(root, "p0002", band=(0.6, 0.8), formats="html")["html"].read_text()
    assert seen["source"] == root / "fit" / "recommender" and seen["player"] == "p0002"
    assert seen["band"] == (0.6, 0.8)
    # with a band the maps are ranked by the probability of landing in it
    assert html.index(">m0002<") < html.index(">m0003<") < html.index(">m0001<")


def test_tiny_and_selection_only_inputs(tmp_path):
    root = write_sample_workspace(tmp_path / "ws", **SMALL)
    pred = pd.read_csv(root / "fit" / "predictions.csv", dtype={"player_id": str, "map_id": str})
    keep = pred[["player_id", "map_id"]].drop_duplicates().head(2)
    pred.merge(keep).to_csv(root / "fit" / "predictions.csv", index=False)  # 2 test pairs per model
    syn = pd.read_csv(root / "synthetic" / "K.csv").drop(columns=["n_traj"])
    syn.to_csv(root / "synthetic" / "K.csv", index=False)
    html = build.write_report(root, n_boot=20)["html"].read_text()
    assert "Only 2 test pairs" in html
    assert not re.search(r">\s*\[?nan", html)  # degenerate numbers show as dashes, never 'nan'
    assert 'data-key="selection"' in html  # best (read as of 32) against argmax without an n_traj column


def test_missing_predictions_for_some_pairs(tmp_path):
    # Player Sim has no synthetic score for some pairs (NaN y_pred): those pairs are left out, not fatal
    root = write_sample_workspace(tmp_path / "ws", **SMALL)
    path = root / "fit" / "predictions.csv"
    pred = pd.read_csv(path, dtype={"player_id": str, "map_id": str})
    sim = pred["model"] == "player_sim:oracle"  # not the reference (player_sim:K is): tested on fewer pairs
    pred.loc[sim & (pred.index % 3 == 0), "y_pred"] = float("nan")
    pred.loc[pred["model"] == "biases", "y_pred"] = float("nan")  # a model with no predictions at all
    pred.to_csv(path, index=False)
    st = describe(load_inputs(root), n_boot=20)
    row = st.configs.set_index("config").loc["player_sim:oracle"]
    assert 0 < row["n_tested"] < (~pred.loc[sim, "y_pred"].isna()).sum() + 1
    assert "biases" not in set(st.summary["config"])
    html = build.write_report(root, n_boot=20, formats="html")["html"].read_text()
    assert html.count("<img ") >= 7
