"""The command line, run as a subprocess: exit codes, stderr, and the files it writes."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from rrc_rrs_pin.rrc_rrs import dynamics, kinematics
from rrc_rrs_pin.rrc_rrs.config import load_config
from rrc_rrs_pin.rrc_rrs.example import CSV_COLUMNS, run_example
from rrc_rrs_pin.outputs import read_csv
from rrc_rrs_pin.rrc_rrs.trajectory import CycloidTrajectory, sample_times

REPO = Path(__file__).resolve().parents[1]
EXPECTED_FILES = {
    "trajectory.csv", "summary.json", "fig2_platform_pose.png", "fig3_theta.png",
    "fig4_omega.png", "fig5_torque.png", "fig6_inertia.png",
}  # fmt: skip


def run_cli(*args, timeout=300, cwd=None):
    env = dict(os.environ, PYTHONPATH=str(REPO))
    return subprocess.run(
        [sys.executable, "-m", "rrc_rrs_pin.run", *map(str, args)],
        capture_output=True, text=True, timeout=timeout, env=env, cwd=cwd or REPO,
    )  # fmt: skip


@pytest.fixture(scope="module")
def paper_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("paper")
    result = run_cli("--no-viz", "--out", out)
    return result, out


def test_no_viz_run_writes_all_outputs(paper_run):
    """--no-viz --out DIR exits 0 and writes the CSV, the JSON and one PNG per paper figure."""
    result, out = paper_run
    assert result.returncode == 0, result.stderr
    assert {p.name for p in out.iterdir()} == EXPECTED_FILES | {".rrc-rrs-pin-set.json"}  # the set and its owner marker
    for name in EXPECTED_FILES - {"trajectory.csv", "summary.json"}:
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "Table 1" in result.stdout and "Table 2" in result.stdout and "mobility 3" in result.stdout


def test_csv_has_the_columns_and_the_librarys_values(paper_run, mech):
    """trajectory.csv has the stated columns, 2001 rows, and values equal to an independent library call."""
    _, out = paper_run
    table = read_csv(out / "trajectory.csv")
    assert tuple(table) == CSV_COLUMNS
    assert len(table["t"]) == 2001 and table["t"][1] == pytest.approx(0.01)
    trajectory = CycloidTrajectory()
    samples = trajectory.sample(sample_times(20.0, 2001))
    inverse = dynamics.driving_torques(mech, samples)
    tau = np.column_stack([table[f"tau{i}"] for i in (1, 2, 3)])
    assert np.abs(tau - inverse.tau).max() < 1e-12
    omega = np.column_stack([table[f"omega{i}"] for i in (1, 2, 3)])
    assert np.abs(omega - inverse.motion.legs.theta_dot).max() < 1e-15
    J = dynamics.inertia_entries(dynamics.generalized_inertia(mech, samples.pose))
    assert np.abs(np.column_stack([table[k] for k in ("J11", "J22", "J33", "J12", "J13", "J23")]) - J).max() < 1e-12
    assert np.all(table["J12"] < 0) and np.all(table["J13"] < 0)  # signs kept


def test_summary_json_has_the_documented_shape(paper_run):
    """summary.json has the documented keys, and its statistics follow from the CSV."""
    _, out = paper_run
    summary = json.loads((out / "summary.json").read_text())
    assert list(summary) == ["parameters", "working_mode", "samples", "torque", "energy", "inertia",
                             "theta_range", "omega_max", "peak_power", "rms_torque", "conditioning"]  # fmt: skip
    assert summary["working_mode"] == "RRR" and summary["samples"] == 2001
    assert summary["parameters"]["m0"] == 8.5 and summary["parameters"]["g"] == 9.8
    assert set(summary["torque"]) == {"tau1", "tau2", "tau3"} and set(summary["energy"]) == {"E1", "E2", "E3", "total"}
    table = read_csv(out / "trajectory.csv")
    for i in (1, 2, 3):
        tau = table[f"tau{i}"]
        assert summary["torque"][f"tau{i}"]["max"] == pytest.approx(np.abs(tau).max(), rel=1e-15)
        assert summary["torque"][f"tau{i}"]["mean"] == pytest.approx(np.abs(tau).mean(), rel=1e-12)
        # Eq. 29 by an independent quadrature of the CSV's columns.
        power = np.abs(tau * table[f"omega{i}"])
        energy = float(np.sum(0.5 * (power[1:] + power[:-1]) * np.diff(table["t"])))
        assert summary["energy"][f"E{i}"] == pytest.approx(energy, rel=1e-12)
        assert summary["theta_range"][f"theta{i}"] == pytest.approx([table[f"theta{i}"].min(), table[f"theta{i}"].max()])
    assert summary["energy"]["total"] == pytest.approx(sum(summary["energy"][f"E{i}"] for i in (1, 2, 3)))
    assert summary["inertia"]["J12"]["max"] == pytest.approx(np.abs(table["J12"]).max())


def test_periodic_config_runs(tmp_path):
    """The periodic screening workload from a config file runs and its torques are inertia-dominated."""
    config = REPO / "rrc_rrs_pin/configs/periodic.toml"
    result = run_cli("--no-viz", "--quiet", "--config", config, "--out", tmp_path)
    assert result.returncode == 0, result.stderr
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["samples"] == 1001
    static = run_example_static(config)
    # The vibration's torques swing far beyond the static (gravity) torques at its centre.
    assert summary["torque"]["tau1"]["max"] > 3 * abs(static[0])


def run_example_static(config_path):
    from rrc_rrs_pin.rrc_rrs.model import rrc_rrs_mechanism as load_mechanism
    from rrc_rrs_pin.rrc_rrs.trajectory import PoseSamples

    config = load_config(config_path)
    mech = load_mechanism(config.params)
    centre = np.array([config.trajectory.centre])
    return dynamics.driving_torques(mech, PoseSamples(np.zeros(1), centre, 0 * centre, 0 * centre)).tau[0]


def test_help_is_helpful():
    """--help exits 0 and names every option."""
    result = run_cli("--help")
    assert result.returncode == 0
    for option in ("--config", "--out", "--no-viz", "--html", "--speed", "--quiet", "--port"):
        assert option in result.stdout


@pytest.mark.parametrize(
    "config_text, words",
    [
        ("[parameters]\nl11 = -1\n", ["'l11'", "> 0"]),
        ("[parameters]\nm1 = 1\n", ["unknown parameter 'm1'"]),
        ("[trajectori]\n", ["unknown table 'trajectori'", "trajectory"]),
        ("[run]\nworking_mode = 'RRQ'\n", ["working mode", "three letters"]),
        ("[run]\nsamples = 1\n", ["'samples' = 1", "minimum of 51"]),
        ("[trajectory]\nkind = 'square'\n", ["unknown trajectory kind 'square'"]),
        ("not toml at all =", ["not valid TOML"]),
        ("[trajectory]\nz_start = 0.45\n", ["leaves the workspace at t = 0 s", "leg"]),
        ("[trajectory]\nz_travel = 0.3\n", ["leaves the workspace at t = ", "cannot reach"]),
        # Overflow, inf and nan name the file, the table, the key and the value or the limit.
        (f"[parameters]\nm0 = {10**400}\n", ["[parameters]", "'m0'", "too large", "1.798e+308"]),
        (f"[trajectory]\nT1 = {10**400}\n", ["[trajectory]", "'T1'", "too large"]),
        ("[trajectory]\nT1 = inf\n", ["[trajectory]", "'T1'", "finite", "inf"]),
        ("[trajectory]\nkind = 'periodic'\nfrequency = inf\n", ["'frequency'", "finite", "inf"]),
        ("[trajectory]\nkind = 'periodic'\nduration = inf\n", ["'duration'", "finite", "inf"]),
        ("[trajectory]\nx_start = nan\n", ["[trajectory]", "'x_start'", "finite", "nan"]),
        ("[trajectory]\nkind = 'periodic'\ncentre = [0.0, nan, 0.0]\n", ["'centre'[1]", "finite"]),
        ("x = " + "[" * 5000 + "]" * 5000 + "\n", ["nests", "too deeply"]),
        ("[trajectory]\nx_start = 1e308\nx_travel = 1e308\n", ["pose [inf,", "at t = 13.25 s", "not finite"]),
        # Bounded work: the sample limit, checked before anything is allocated.
        ("[run]\ndt = 1e-6\n", ["[run]", "'dt' = 1e-06 s", "2e+07 samples", "limit is 2000000"]),
        ("[run]\ndt = 1e-9\n", ["'dt' = 1e-09 s", "limit is 2000000"]),
        ("[run]\ndt = 1e-300\n", ["'dt' = 1e-300 s", "limit is 2000000"]),
        (f"[run]\nsamples = {10**18}\n", ["'samples' = 1000000000000000000", "limit of 2000000"]),
        # Sampling sanity: enough samples per motion and per period.
        ("[run]\nsamples = 2\n", ["'samples' = 2", "minimum of 51"]),
        ("[trajectory]\nkind = 'periodic'\nfrequency = 1e6\n[run]\ndt = 0.002\n",
         ["'samples' = 1001", "samples per period", "at least 50"]),
        ("[run]\nsamples = 2001\ndt = 0.01\n", ["'samples' or 'dt', not both"]),
        ("[run]\nsamples = 2001.0\n", ["'samples'", "integer"]),
        # The silent wrong answer: the motion crosses det Jx = 0 between two samples.
        ("[trajectory]\nx_start = 0.2\nx_travel = 0.1\nz_start = 0.24\nz_travel = 0.0\ngamma_travel = 0.0\n",
         ["direct singularity of Jx between t = 11.63 s and 11.64 s", "changes sign"]),
    ],
)
def test_bad_input_gives_one_line_exit_2_and_no_files(tmp_path, config_text, words):
    """A bad config or an unreachable trajectory: exit 2, one line on stderr, no traceback, no files."""
    config = tmp_path / "bad.toml"
    config.write_text(config_text)
    out = tmp_path / "out"
    result = run_cli("--no-viz", "--config", config, "--out", out)
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert "Traceback" not in result.stderr
    for word in words:
        assert word in lines[0]
    assert not out.exists()


def test_unreachable_time_is_the_first_one(tmp_path):
    """The unreachable-pose message gives the first unreachable sample's time."""
    config = tmp_path / "far.toml"
    config.write_text("[trajectory]\nz_travel = 0.3\n")
    result = run_cli("--no-viz", "--config", config, "--out", tmp_path / "out")
    message = result.stderr.strip()
    t_reported = float(message.split("at t = ")[1].split(" s")[0])
    cfg = load_config(config)
    t = sample_times(cfg.trajectory.duration, cfg.samples)
    reach = np.hypot(*kinematics.leg_targets(cfg.params, cfg.trajectory.sample(t).pose)).max(axis=1)
    first = t[np.argmax(reach > 0.4)]
    assert t_reported == pytest.approx(first, abs=1e-3)


def test_unwritable_output_folder_is_one_line(tmp_path):
    """An output folder that cannot be written (a path under a file) gives exit 2 and one line."""
    blocker = tmp_path / "file"
    blocker.write_text("x")
    result = run_cli("--no-viz", "--out", blocker / "out")
    assert result.returncode == 2
    assert len(result.stderr.strip().splitlines()) == 1 and "Traceback" not in result.stderr
    assert str(blocker) in result.stderr


def test_missing_config_file_is_one_line(tmp_path):
    """A config path that does not exist gives exit 2 and names the path."""
    result = run_cli("--no-viz", "--config", tmp_path / "nope.toml", "--out", tmp_path / "out")
    assert result.returncode == 2 and "nope.toml" in result.stderr and len(result.stderr.strip().splitlines()) == 1


def test_chunked_run_equals_a_run_in_one_chunk(mech, monkeypatch, tmp_path):
    """Streaming the run in chunks of 7 samples gives the same CSV, statistics and kept samples as one chunk."""
    from rrc_rrs_pin.rrc_rrs import example
    from rrc_rrs_pin.rrc_rrs.config import RunConfig
    from rrc_rrs_pin.outputs import CsvStream

    config = RunConfig(trajectory=CycloidTrajectory(T1=2.0), samples=301)
    results = {}
    for chunk in (301, 7):
        monkeypatch.setattr(example, "CHUNK", chunk)
        with open(tmp_path / f"{chunk}.csv", "w") as handle:
            results[chunk] = run_example(mech, config, csv=CsvStream(handle, CSV_COLUMNS))
    whole, chunked = results[301], results[7]
    assert (tmp_path / "301.csv").read_bytes() == (tmp_path / "7.csv").read_bytes()
    assert np.array_equal(whole.tau, chunked.tau) and np.array_equal(whole.q, chunked.q)
    assert chunked.summary["energy"]["total"] == pytest.approx(whole.summary["energy"]["total"], rel=1e-13)
    for motor, stats in whole.summary["torque"].items():
        assert chunked.summary["torque"][motor] == pytest.approx(stats, rel=1e-13)
    assert chunked.summary["conditioning"] == whole.summary["conditioning"]


def test_conditioning_minimum_matches_the_kinematics_pose_jacobian(paper_run):
    """summary.json's conditioning minimum and its time equal the least 1/cond of
    dtheta/d(x_p, z_p, b4 gamma) over the CSV's poses, from kinematics.pose_jacobian (another route)."""
    _, out = paper_run
    summary = json.loads((out / "summary.json").read_text())["conditioning"]
    table = read_csv(out / "trajectory.csv")
    pose = np.column_stack([table["x_p"], table["z_p"], table["gamma"]])
    params = load_config(None).params
    K = kinematics.pose_jacobian(params, pose)  # dx/dtheta
    J = np.linalg.inv(K) @ np.diag([1.0, 1.0, 1.0 / params.b4])  # gamma as an arc of radius b4
    index = 1.0 / np.linalg.cond(J)
    k = int(np.argmin(index))
    assert summary["min"] == pytest.approx(index[k], rel=1e-9)
    assert summary["t"] == table["t"][k] and summary["pose"] == pytest.approx(pose[k].tolist())


def test_the_singular_config_crosses_where_the_message_says(tmp_path):
    """The direct singularity the CLI reports lies between the two times it prints (closed-form bisection)."""
    config = tmp_path / "singular.toml"
    config.write_text("[trajectory]\nx_start = 0.2\nx_travel = 0.1\nz_start = 0.24\nz_travel = 0.0\ngamma_travel = 0.0\n")
    result = run_cli("--no-viz", "--config", config, "--out", tmp_path / "out")
    assert result.returncode == 2
    start, end = (float(v) for v in result.stderr.split("between t = ")[1].split(":")[0].replace(" s", "").split(" and "))
    trajectory = load_config(config).trajectory
    det = lambda t: np.linalg.det(np.linalg.inv(kinematics.pose_jacobian(load_config(None).params, trajectory.sample([t]).pose[0])))  # noqa: E731
    assert det(start) * det(end) < 0 and end - start == pytest.approx(0.01)
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize(
    "flags, words",
    [
        (["--port", "70000", "--no-viz"], ["--port must be in 1..65535", "70000"]),
        (["--out", ""], ["--out must name a folder"]),
        (["--speed", "1e-300"], ["--speed must be in [0.001, 1000]", "1e-300"]),
        (["--speed", "nan"], ["--speed must be in", "nan"]),
        (["--host", "example.org"], ["--host must be an IP address", "example.org"]),
        (["--config", "/dev/zero"], ["/dev/zero is not a regular file"]),
        (["--config", "."], ["cannot read config", "Is a directory"]),
    ],
)
def test_bad_flags_give_one_line_exit_2_and_no_files(tmp_path, flags, words):
    """Bad option values and non-file configs: exit 2, one line naming the value and the limit, nothing written."""
    result = run_cli(*flags, "--out", tmp_path / "out") if "--out" not in flags else run_cli(*flags, cwd=tmp_path)
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in result.stderr, result.stderr
    for word in words:
        assert word in lines[0]
    assert list(tmp_path.iterdir()) == []


def test_a_byte_order_mark_is_accepted(tmp_path):
    """A config saved with a UTF-8 byte-order mark reads as the same config without it."""
    text = "[parameters]\nm0 = 9.0\n[run]\nsamples = 301\n"
    (tmp_path / "bom.toml").write_bytes(b"\xef\xbb\xbf" + text.encode())
    (tmp_path / "plain.toml").write_text(text)
    assert load_config(tmp_path / "bom.toml") == load_config(tmp_path / "plain.toml")
    assert load_config(tmp_path / "bom.toml").params.m0 == 9.0


def test_the_run_solves_the_inverse_kinematics_once_per_sample(mech, monkeypatch):
    """run_example solves the legs once per chunk, inside tree_motion, and calls no other IK entry point:
    one motion feeds both tau and J-hat (dynamics.driving_torques and generalized_inertia would solve twice more)."""
    from rrc_rrs_pin.rrc_rrs import example
    from rrc_rrs_pin.rrc_rrs.config import RunConfig

    calls = {"tree_motion": 0, "_solve_legs": 0, "inverse_kinematics": 0, "closed_form_velocity_basis": 0}
    for name in calls:
        original = getattr(kinematics, name)

        def counted(*args, _name=name, _original=original, **kwargs):
            calls[_name] += 1
            return _original(*args, **kwargs)

        monkeypatch.setattr(kinematics, name, counted)
    monkeypatch.setattr(example, "CHUNK", 100)
    result = run_example(mech, RunConfig(trajectory=CycloidTrajectory(T1=2.0), samples=301))
    # 301 samples in chunks of 100: four tree motions, each solving the legs once inside it.
    assert calls == {"tree_motion": 4, "_solve_legs": 4, "inverse_kinematics": 0, "closed_form_velocity_basis": 0}
    assert result.summary["samples"] == 301
