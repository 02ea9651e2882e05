"""The `camber` command's shared behaviour: help, version, one-line errors."""

from __future__ import annotations

from conftest import run_camber


def test_help_lists_commands() -> None:
    r = run_camber("--help")
    assert r.returncode == 0
    assert "profiles" in r.stdout
    assert "usage: camber" in r.stdout


def test_version() -> None:
    r = run_camber("--version")
    assert r.returncode == 0
    assert r.stdout.startswith("camber ")


def test_unknown_command_is_one_line_exit_2() -> None:
    r = run_camber("no-such-command")
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert "Traceback" not in r.stderr


def test_subcommand_help() -> None:
    r = run_camber("profiles", "--help")
    assert r.returncode == 0
    assert "show" in r.stdout


def test_debug_flag_gives_traceback() -> None:
    r = run_camber("profiles", "show", "no-such-profile", "--debug")
    assert r.returncode != 0
    assert "Traceback" in r.stderr
