"""The PD-gain study: its scores against single runs, its outputs and its command line."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from rrc_rrs_pin.rrc_rrs import dynamics, kinematics, reduced
from rrc_rrs_pin.cli import gains
from rrc_rrs_pin.errors import ParameterError
from rrc_rrs_pin.rrc_rrs.grid_law import GridTorqueLaw
from rrc_rrs_pin.rrc_rrs.model import rrc_rrs_mechanism
from rrc_rrs_pin.rrc_rrs.trajectory import PeriodicScreening

SHORT = PeriodicScreening(duration=0.6)
ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def sweep(mech):
    """A 3 x 3 study on 0.6 s of the screening motion: small, but with the full pipeline."""
    return gains.gain_sweep(mech, SHORT, np.array([30.0, 300.0, 3000.0]), np.array([3.0, 30.0, 300.0]))


def test_scores_equal_a_single_run_of_the_same_pair(mech, sweep):
    """One pair's RMS error and peak torque equal those of simulate_reduced on the heavier plant alone."""
    kp, kd = sweep.kp[1], sweep.kd[2]
    plant = rrc_rrs_mechanism(mech.params.replace(m0=mech.params.m0 * gains.DEFAULT_PAYLOAD_SCALE))
    law = GridTorqueLaw.computed_torque(mech, SHORT, gains.DEFAULT_DT, kp=kp, kd=kd)
    x0, xd0 = reduced.reduced_state(mech, *kinematics.trajectory_state(mech, SHORT, 0.0))
    run = reduced.simulate_reduced(plant, x0 + np.array(gains.DEFAULT_START_ERROR), xd0, law,
                                   dt=gains.DEFAULT_DT, duration=SHORT.duration, integrator="euler")
    error = dynamics.actuator_angles(plant, run.q) - kinematics.solve_legs(mech.params, SHORT.sample(run.t).pose)[0]
    assert sweep.rms_error[2, 1] == pytest.approx(np.sqrt(np.mean(error**2)), rel=1e-9)
    assert sweep.max_error[2, 1] == pytest.approx(np.abs(error).max(), rel=1e-9)
    assert sweep.peak_torque[2, 1] == pytest.approx(np.abs(run.tau).max(), rel=1e-9)


def test_stiffer_gains_track_the_heavier_payload_better(sweep):
    """At a well-damped Kd, raising Kp lowers the tracking error the payload mismatch causes."""
    row = sweep.rms_error[1]  # Kd = 30
    assert np.all(np.isfinite(row)) and np.all(np.diff(row) < 0)


def test_best_pair_is_the_lowest_error_within_the_torque_limit(sweep):
    """The best pair has the smallest RMS error among completed runs under the torque limit."""
    limit = sweep.workload["torque_limit_Nm"]
    ok = sweep.completed & (sweep.peak_torque <= limit)
    i, j = np.unravel_index(np.argmin(np.where(ok, sweep.rms_error, np.inf)), ok.shape)
    assert sweep.best == (sweep.kp[j], sweep.kd[i])


def test_outputs_are_written_and_read_back(sweep, tmp_path):
    """gains.png, gains.csv and gains.json are written; the CSV has one row per pair, the JSON the best pair."""
    png, csv, js = gains.write_outputs(sweep, tmp_path)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    rows = csv.read_text().splitlines()
    assert rows[0] == "kp,kd,completed,rms_error,max_error,peak_torque" and len(rows) == 1 + sweep.kp.size * sweep.kd.size
    best = json.loads(js.read_text())["best"]
    assert (best["kp_Nm_per_rad"], best["kd_Nms_per_rad"]) == sweep.best
    assert not list(tmp_path.glob(".*.tmp"))


def test_bad_gain_grids_are_rejected():
    """A non-positive or inverted range, or a fractional count, is a ParameterError naming the option."""
    with pytest.raises(ParameterError, match="--kp range"):
        gains.gain_grid(-1.0, 10.0, 3, "--kp")
    with pytest.raises(ParameterError, match="count"):
        gains.gain_grid(1.0, 10.0, 2.5, "--kd")


def _cli(*args, cwd):
    return subprocess.run([sys.executable, "-m", "rrc_rrs_pin", "gains", *args], capture_output=True, text=True, cwd=cwd)


def test_cli_writes_the_study(tmp_path):
    """python -m rrc_rrs_pin gains with a short config writes its three files and names the best pair."""
    config = tmp_path / "short.toml"
    config.write_text('[trajectory]\nkind = "periodic"\nduration = 0.3\n')
    out = _cli("--config", str(config), "--out", str(tmp_path / "out"), "--kp", "100", "1000", "2", "--kd", "10", "40", "2", cwd=ROOT)
    assert out.returncode == 0, out.stderr
    assert out.stdout.startswith("best of 4 pairs: Kp = ")
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == [".rrc-rrs-pin-set.json", "gains.csv", "gains.json", "gains.png"]


@pytest.mark.parametrize("args, text", [(["--kp", "0", "10", "3"], "--kp range"), (["--dt", "-1"], "--dt")])
def test_cli_bad_input_is_one_line_with_exit_2(tmp_path, args, text):
    """Bad options give exit code 2 and a single stderr line naming the option, no traceback."""
    out = _cli(*args, "--out", str(tmp_path), cwd=ROOT)
    assert out.returncode == 2
    assert out.stderr.count("\n") == 1 and text in out.stderr and "Traceback" not in out.stderr


def test_the_generic_study_scores_equal_a_single_run_on_the_five_bar(tmp_path):
    """closedloop.gain_sweep on the five-bar (heavier plant, start off the reference): one pair's scores equal its single run's."""
    from rrc_rrs_pin import closedloop

    from .models import mechanisms
    from .test_closedloop_reduced import reference_motion

    theta0, guess = np.array([1.9, 1.2]), {"left_elbow": -1.3, "right_elbow": 1.3}

    def coordinates(distal_mass, folder):
        mech = closedloop.load_mechanism(*mechanisms.five_bar(distal_mass).write(folder), visuals=False)
        q = np.zeros(mech.model.nq)
        for joint, value in guess.items():
            q[mech.joint_index_q(joint)] = value
        return closedloop.ActuatedCoordinates(mech, closedloop.assemble(mech, theta0, q).q)

    model, plant = coordinates(40.0, tmp_path / "model"), coordinates(48.0, tmp_path / "plant")  # a 20 % heavier plant
    dt, duration = 1e-3, 0.1
    reference = reference_motion(theta0, duration, 2 * int(round(duration / dt)) + 1)
    kp, kd = np.array([200.0, 2000.0]), np.array([20.0, 200.0])
    start = theta0 + np.array([0.01, -0.01])
    sweep = closedloop.gain_sweep(model, reference, kp, kd, x0=start, x_dot0=np.zeros(2), dt=dt, plant_coordinates=plant)
    assert sweep.completed.all() and sweep.rms_error.shape == (2, 2)
    law = closedloop.FeedForwardPD.tracking(model, *reference, kp[1], kd[0])
    run = closedloop.simulate_reduced(plant, start, np.zeros(2), law, dt=dt, duration=duration, integrator="semi_implicit_euler")
    error = run.x - reference[1][::2]
    assert sweep.rms_error[0, 1] == pytest.approx(np.sqrt(np.mean(error**2)), rel=1e-9)
    assert sweep.max_error[0, 1] == pytest.approx(np.abs(error).max(), rel=1e-9)
    assert sweep.peak_torque[0, 1] == pytest.approx(np.abs(run.tau).max(), rel=1e-9)
    assert sweep.rms_error[1, 1] < sweep.rms_error[0, 0]  # stiffer and better damped tracks the heavier plant better
