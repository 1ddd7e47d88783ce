"""The CLI's error mapping: user errors exit 1 with one clear line, no traceback."""

from __future__ import annotations

import pytest

from generator.errors import MapError
from psp.cli import format_error, main


def test_help_exits_zero(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--help"])
    assert exc.value.code == 0
    assert "examples:" in capsys.readouterr().out


def test_no_command_is_usage_error(capsys):
    assert main([]) == 2


def test_error_message_names_file_and_field():
    err = MapError(
        "expected a number, got 'abc'", file="maps/x/Info.dat", field="_beatsPerMinute", hint="fix the Info file"
    )
    text = format_error(err)
    assert text.startswith("error: maps/x/Info.dat: _beatsPerMinute: expected a number")
    assert "hint: fix the Info file" in text
