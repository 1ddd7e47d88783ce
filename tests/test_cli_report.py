"""`psp report` through psp.cli.main: exit codes, outputs and error text."""

from __future__ import annotations

import pytest

from psp.cli import main
from reports.sample import write_sample_workspace

SMALL = dict(n_players=12, n_maps=10, embeds=(2, 4), seeds=(0, 1))


@pytest.fixture(scope="module")
def ws(tmp_path_factory):
    return write_sample_workspace(tmp_path_factory.mktemp("cli") / "ws", **SMALL)


def test_report_writes_default_paths(ws, capsys):
    assert main(["report", "--workspace", str(ws), "--bootstrap", "20"]) == 0
    out = capsys.readouterr().out
    assert (ws / "report" / "report.html").stat().st_size > 10_000
    assert (ws / "report" / "report.pdf").read_bytes()[:5] == b"%PDF-"
    assert "wrote html:" in out and "wrote pdf:" in out


def test_report_out_and_format(ws, tmp_path):
    assert (
        main(
            [
                "report",
                "--workspace",
                str(ws),
                "--format",
                "html",
                "--out",
                str(tmp_path / "r.html"),
                "--bootstrap",
                "20",
                "--run",
                str(ws / "fit"),
            ]
        )
        == 0
    )
    assert (tmp_path / "r.html").exists() and not (tmp_path / "r.pdf").exists()


def test_player_report_via_cli(ws):
    assert main(["report", "--workspace", str(ws), "--player", "p0001", "--format", "html", "--band", "0.5,0.9"]) == 0
    assert (ws / "report" / "player-p0001.html").exists()


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--workspace", "{tmp}/missing"], "workspace folder does not exist"),
        (["--workspace", "{ws}", "--format", "docx"], "expected formats"),
        (["--workspace", "{ws}", "--run", "{tmp}/nofit"], "run folder does not exist"),
        (["--workspace", "{ws}", "--player", "nobody", "--format", "html"], "unknown player"),
        (["--workspace", "{ws}", "--bootstrap", "3"], "bootstrap"),
    ],
)
def test_user_errors_exit_1_with_message(ws, tmp_path, capsys, argv, message):
    argv = [a.format(tmp=tmp_path, ws=ws) for a in argv]
    assert main(["report", *argv]) == 1
    err = capsys.readouterr().err
    assert err.startswith("error: ") and message in err and "Traceback" not in err


def test_bad_band_is_usage_error(ws, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["report", "--workspace", str(ws), "--band", "0.9,0.1"])
    assert exc.value.code == 2
    assert "LO <= HI" in capsys.readouterr().err


def test_help_has_examples(capsys):
    with pytest.raises(SystemExit):
        main(["report", "--help"])
    assert "examples:" in capsys.readouterr().out


def test_report_on_a_folder_that_is_not_a_workspace_is_an_error(tmp_path, capsys):
    from psp.cli import main

    (tmp_path / "photos").mkdir()
    (tmp_path / "photos" / "a.jpg").write_bytes(b"x")
    assert main(["report", "--workspace", str(tmp_path / "photos"), "--format", "html"]) == 1
    assert "not a psp workspace" in capsys.readouterr().err
    assert sorted(p.name for p in (tmp_path / "photos").iterdir()) == ["a.jpg"]
