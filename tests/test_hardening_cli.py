"""Every command keeps run's promises: one line and exit 2 on bad input, 130/143 on signals, no traceback,
the previous output set byte-identical with no temporary left, and a refused oversize request cheap in memory.

Each case is a subprocess of ``python -m rrc_rrs_pin``, as a user would type it.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from rrc_rrs_pin.outputs import MARKER, OutputSet

ROOT = Path(__file__).resolve().parent.parent
RSS_LIMIT_KB = 1_000_000
"""Peak RSS a refused request may reach [kB]: under 1 GB."""

SINGULAR_PERIODIC = '[trajectory]\nkind = "periodic"\namplitude = [0.0, 0.0, 0.9]\n'
"""A vibration whose rotation crosses det Jx = 0 between samples (at t = 0.533 s)."""


def command(*args, stdout=subprocess.PIPE, timeout=120, cwd=ROOT):
    """Run ``python -m rrc_rrs_pin ARGS``; return (exit code, stdout, stderr)."""
    process = subprocess.Popen([sys.executable, "-m", "rrc_rrs_pin", *map(str, args)], cwd=cwd, stdout=stdout,
                               stderr=subprocess.PIPE, text=True, env={**os.environ, "PYTHONPATH": str(ROOT)})  # fmt: skip
    try:
        out, err = process.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        process.kill()
        pytest.fail(f"{args} did not answer within {timeout} s")
    return process.returncode, out, err


def refused(*args, words=(), timeout=120):
    """Assert one line on stderr, exit 2, no traceback; return the line and the peak RSS [kB]."""
    process = subprocess.Popen([sys.executable, "-m", "rrc_rrs_pin", *map(str, args)], cwd=ROOT, stdout=subprocess.DEVNULL,
                               stderr=subprocess.PIPE, text=True, env={**os.environ, "PYTHONPATH": str(ROOT)})  # fmt: skip
    deadline = time.monotonic() + timeout
    while True:
        pid, status, usage = os.wait4(process.pid, os.WNOHANG)
        if pid:
            break
        if time.monotonic() > deadline:
            process.kill()
            pytest.fail(f"{args} did not answer within {timeout} s")
        time.sleep(0.02)
    process.returncode = os.waitstatus_to_exitcode(status)
    with process.stderr:
        err = process.stderr.read()
    lines = err.strip().splitlines()
    assert process.returncode == 2, err
    assert len(lines) == 1 and "Traceback" not in err, err
    for word in words:
        assert word in lines[0], lines[0]
    return lines[0], usage.ru_maxrss


def snapshot(folder: Path) -> dict:
    """{relative path: bytes} of every file under ``folder``, hidden ones included."""
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def make_set(folder: Path, command_name: str, names=("summary.json", "trajectory.csv")) -> dict:
    """An output set of ``command_name`` in ``folder``, as that command would leave it; returns its snapshot."""
    with OutputSet(folder, list(names), command=command_name) as staged:
        for name in names:
            staged.path(name).write_text(f"{command_name}'s {name}\n")
    return snapshot(folder)


# --------------------------------------------------------------------------- output sets across commands


@pytest.mark.parametrize(
    "owner, args",
    [
        ("run", ["study", "sweep", "--config", "rrc_rrs_pin/configs/studies/sweep.toml", "--workers", "0"]),
        ("study sweep", ["study", "workspace", "--config", "rrc_rrs_pin/configs/studies/workspace.toml", "--workers", "0", "--no-html"]),
        ("study sweep", ["run", "--no-viz"]),
        ("run", ["gains", "--kp", "100", "1000", "2", "--kd", "10", "40", "2"]),
    ],
    ids=["sweep-into-run", "workspace-into-sweep", "run-into-sweep", "gains-into-run"],
)
def test_a_folder_holding_another_commands_set_is_refused(tmp_path, owner, args):
    """The marker names the owner; another command is refused in one line and changes nothing."""
    out = tmp_path / "out"
    before = make_set(out, owner)
    line, _ = refused(*args, "--out", out, words=(f"holds the outputs of 'rrc-rrs-pin {owner}'", str(out)))
    assert snapshot(out) == before


def test_html_naming_a_file_of_the_set_is_refused(tmp_path):
    """run --html OUT/summary.json would replace the data with the animation."""
    out = tmp_path / "out"
    before = make_set(out, "run")
    refused("run", "--no-viz", "--out", out, "--html", out / "summary.json", words=("is a file of the output set",))
    assert snapshot(out) == before


def test_gains_with_an_infinite_torque_limit_writes_nothing(tmp_path):
    """--torque-limit inf is refused before any work; the previous set stays byte-identical."""
    out = tmp_path / "out"
    before = make_set(out, "gains", names=("gains.csv", "gains.json", "gains.png"))
    refused("gains", "--out", out, "--torque-limit", "inf", words=("--torque-limit", "inf"))
    assert snapshot(out) == before


def test_a_study_writes_one_marked_set_and_a_run_killed_leaves_no_stale_staging(tmp_path):
    """gains writes its three files and its marker; a .staging-* left by a SIGKILL is gone afterwards."""
    out = tmp_path / "out"
    (out / ".staging-killed").mkdir(parents=True)
    (out / ".staging-killed" / "gains.csv").write_text("half a file")
    code, stdout, err = command("gains", "--out", out, "--kp", "100", "1000", "2", "--kd", "10", "40", "2")
    assert code == 0, err
    assert sorted(p.name for p in out.iterdir()) == [MARKER, "gains.csv", "gains.json", "gains.png"]
    assert json.loads((out / MARKER).read_text()) == {"command": "gains", "files": ["gains.csv", "gains.json", "gains.png"]}


# --------------------------------------------------------------------------- caps and bad values


@pytest.mark.parametrize(
    "args, words",
    [
        (["--kp", "10", "1e5", "inf"], ["--kp N must be a whole number >= 1", "inf"]),
        (["--kp", "10", "1e5", "nan"], ["--kp N must be a whole number >= 1", "nan"]),
        (["--kp", "10", "1e5", "1e300"], ["pairs x steps", "above the limit", "--max-work"]),
        (["--kp", "10", "1e5", "1e5"], ["pairs x steps", "above the limit", "--max-work"]),
        (["--dt", "1e-9"], ["pairs x steps", "above the limit"]),
        (["--dt", "10"], ["--dt must be in (0, 0.00667] s", "10.0"]),
        (["--kd", "0", "10", "4"], ["--kd range must satisfy 0 < min <= max"]),
        (["--payload-scale", "nan"], ["--payload-scale must be a finite number > 0"]),
    ],
)
def test_gains_refuses_bad_grids_and_oversize_work_cheaply(tmp_path, args, words):
    """Each is one line and exit 2, decided before any array of that size exists (peak RSS < 1 GB)."""
    _, rss = refused("gains", "--out", tmp_path / "out", *args, words=words)
    assert rss < RSS_LIMIT_KB
    assert not (tmp_path / "out").exists()


def test_gains_refuses_a_motion_that_crosses_a_singularity(tmp_path):
    """As run does: the crossing is named with its kind and time, and nothing is written."""
    config = tmp_path / "singular.toml"
    config.write_text(SINGULAR_PERIODIC)
    refused("gains", "--config", config, "--out", tmp_path / "out", words=("direct singularity", "0.533"))
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("cmd", ["run", "gains"])
def test_a_fifo_or_a_device_as_config_is_refused_at_once(tmp_path, cmd):
    """A FIFO would block open() forever; /dev/zero would be read without end."""
    fifo = tmp_path / "config.toml"
    os.mkfifo(fifo)
    refused(cmd, "--config", fifo, "--out", tmp_path / "out", words=("is not a regular file",), timeout=30)
    refused(cmd, "--config", "/dev/zero", "--out", tmp_path / "out", words=("is not a regular file",), timeout=30)


@pytest.mark.parametrize(
    "text, words",
    [
        ("[run]\nsamples = 1" + "0" * 5000 + "\n", ["4300 digits"]),
        ("[run]\nsamples = 1" + "0" * 40 + "\n", ["'samples'", "more than the 19 digits"]),
        ("[parameters]\nlink_width = 1e200\n", ["'link_width'", "exceeds the limit of 1000 m"]),
        ('[trajectory]\nkind = "periodic"\nramp = 1e-6\n', ["samples per period of 1e-06 s"]),
        ("[run]\nworking_mode = 3\n", ["'working_mode' must be a string"]),
    ],
    ids=["5000-digits", "40-digits", "width-1e200", "ramp-under-dt", "int-mode"],
)
def test_bad_config_values_are_one_line(tmp_path, text, words):
    """Integers past any digit limit, an overflowing width, a ramp far shorter than dt: one line each."""
    config = tmp_path / "bad.toml"
    config.write_text(text)
    refused("run", "--no-viz", "--config", config, "--out", tmp_path / "out", words=words)


@pytest.mark.parametrize("host", ["224.0.0.1", "255.255.255.255", "ff02::1", "240.0.0.1"])
def test_run_refuses_a_host_that_is_not_unicast(tmp_path, host):
    """Multicast, broadcast and reserved addresses are no place for the page."""
    refused("run", "--host", host, "--out", tmp_path / "out", words=("--host", host, "not one a page can listen on"))


# --------------------------------------------------------------------------- standard output, signals


def test_gains_on_a_full_stdout_is_one_line(tmp_path):
    """> /dev/full: the outputs are written, the failure to print them is one line, exit 2."""
    with open("/dev/full", "w") as full:
        code, _, err = command("gains", "--out", tmp_path / "out", "--kp", "100", "1000", "2", "--kd", "10", "40", "2", stdout=full)
    assert code == 2 and err.strip().splitlines() == [
        "python -m rrc_rrs_pin gains: error: cannot write to the standard output: No space left on device"
    ], err
    assert (tmp_path / "out" / "gains.json").is_file()


def test_run_on_a_closed_stdout_is_one_line(tmp_path):
    """stdout closed (a pager quit): one line, exit 2, no 'Exception ignored' at exit."""
    read, write = os.pipe()
    os.close(read)
    with os.fdopen(write, "w") as closed:
        code, _, err = command("run", "--no-viz", "--quiet", "--out", tmp_path / "out", stdout=closed)
    assert code == 2 and err.strip().splitlines() == [
        "python -m rrc_rrs_pin.run: error: cannot write to the standard output: it was closed"
    ], err


def _started(args):
    """Start a command in its own session, so that a signal to its group reaches it and its children only."""
    return subprocess.Popen([sys.executable, "-m", "rrc_rrs_pin", *map(str, args)], cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env={**os.environ, "PYTHONPATH": str(ROOT)},
                            start_new_session=True)  # fmt: skip


@pytest.mark.parametrize("signum, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_gains_stops_on_a_signal_with_one_line_and_nothing_written(tmp_path, signum, code):
    """Ctrl-C exits 130 and SIGTERM 143 while the rollout runs; the previous set stays, no staging is left."""
    out = tmp_path / "out"
    before = make_set(out, "gains", names=("gains.csv", "gains.json", "gains.png"))
    # The output set's staging folder exists only once the study is computed; a grid of 3600 pairs, past the
    # default --max-work, keeps it busy for about 10 s here (the whole command took under 6 s at 1600 pairs on a
    # faster machine, and the signal came too late). It also shows that a raised --max-work raises the rollout's
    # memory limit with it.
    process = _started(["gains", "--out", out, "--kp", "10", "1e5", "60", "--kd", "0.3", "3000", "60", "--max-work", "1e7"])
    time.sleep(4.0)  # past the imports, into the computation
    os.killpg(process.pid, signum)
    _, err = process.communicate(timeout=60)
    assert process.returncode == code, err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    assert snapshot(out) == before
