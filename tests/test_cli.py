"""The one command line, ``rrc-rrs-pin run|study|gains``: dispatch, help and bad subcommands, as a user types them."""

import subprocess
import sys

import pytest

from rrc_rrs_pin.cli import SUBCOMMANDS


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "rrc_rrs_pin", *args], capture_output=True, text=True, timeout=120)


def test_help_lists_every_subcommand():
    result = _cli("--help")
    assert result.returncode == 0 and result.stderr == ""
    for name in ("run", "study", "gains"):
        assert f"  {name} " in result.stdout


@pytest.mark.parametrize("args", [(), ("bogus",), ("--config", "x.toml")])
def test_a_missing_or_unknown_subcommand_is_one_line_and_exit_2(args):
    result = _cli(*args)
    assert result.returncode == 2 and result.stdout == ""
    assert "Traceback" not in result.stderr
    if args:
        assert result.stderr.count("\n") == 1 and "valid: run, study, gains" in result.stderr


@pytest.mark.parametrize("name", sorted(SUBCOMMANDS))
def test_each_subcommand_answers_its_own_help(name):
    result = _cli(name, "--help")
    assert result.returncode == 0, result.stderr
    assert result.stdout.startswith("usage:")


def test_the_kept_entry_points_are_the_same_commands():
    """``python -m rrc_rrs_pin.run`` and ``python -m rrc_rrs_pin.study`` still work and print the same help."""
    for name in ("run", "study"):
        kept = subprocess.run([sys.executable, "-m", f"rrc_rrs_pin.{name}", "--help"], capture_output=True, text=True, timeout=120)
        assert kept.returncode == 0 and kept.stdout == _cli(name, "--help").stdout


@pytest.mark.parametrize("signum, code, line", [
    ("SIGTERM", 143, "rrc-rrs-pin slow: stopped by signal SIGTERM"),
    ("SIGINT", 130, "rrc-rrs-pin slow: interrupted while starting; nothing was written"),
])  # fmt: skip
def test_a_signal_during_the_subcommands_imports_is_one_line(tmp_path, signum, code, line):
    """A subcommand module that receives the signal while it is imported (as numpy and Pinocchio take their
    second): one line and the command's exit code, not a traceback or a death by signal."""
    import subprocess
    import sys

    (tmp_path / "slow_start.py").write_text(f"import os, signal\nos.kill(os.getpid(), signal.{signum})\n")
    script = (
        f"import sys; sys.path.insert(0, {str(tmp_path)!r}); from rrc_rrs_pin import cli; "
        "cli.SUBCOMMANDS['slow'] = ('slow_start', 'a module that is signalled while it is imported'); "
        "sys.exit(cli.main(['slow']))"
    )
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=60)
    assert out.returncode == code, out.stderr
    assert out.stderr.strip() == line
