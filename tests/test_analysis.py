"""Tests of rrc_rrs_pin.rrc_rrs.analysis: Eq. 29 energies, |.| statistics, the summary and its tables."""

from __future__ import annotations

import dataclasses
import json
import math
import re

import numpy as np
import pytest

from rrc_rrs_pin.rrc_rrs.analysis import (
    J_HAT_NAMES,
    MotorReport,
    abs_statistics,
    format_tables,
    motor_energy,
    motor_report,
    peak_power,
    peak_torque,
    rms,
    summarize,
)
from rrc_rrs_pin.errors import ParameterError
from rrc_rrs_pin.rrc_rrs.parameters import Parameters
from rrc_rrs_pin.rrc_rrs.working_modes import PAPER_MODE

EXACT_RTOL = 1e-12
"""For results the trapezoid rule gives exactly (constant or linear integrands): only float rounding remains."""

SMOOTH_QUADRATURE_RTOL = 1e-5
"""For |6 cos| over 2000 steps: the trapezoid's O(h^2) error is about 1e-6 relative, kinks included."""

TABLE_DIGITS_RTOL = 1e-5
"""The tables print the largest value of each with 6 significant digits: rounding is below 5e-6 relative."""

T1 = 20.0
"""Duration of the paper's screening trajectory, Eq. 30 [s]."""


def cycloid_motion(n: int = 401):
    """Synthetic motion on the paper's cycloid pose, with made-up smooth theta, tau and J-hat.

    Returns (t, pose, theta, omega, tau, J_hat) with shapes (N,), (N,3),
    (N,3), (N,3), (N,3), (N,6). The J-hat coupling terms J12 and J13 are
    negative throughout, as along the paper's example.
    """
    t = np.linspace(0.0, T1, n)
    s = t / T1 - np.sin(2.0 * np.pi * t / T1) / (2.0 * np.pi)
    pose = np.column_stack([-0.1 * s + 0.05, 0.12 * s + 0.18, np.pi * (s - 0.5) / 9.0])
    theta = np.column_stack([0.4 + 0.6 * s, 0.9 + 0.3 * s, 1.1 + 0.5 * s])
    s_dot = (1.0 - np.cos(2.0 * np.pi * t / T1)) / T1
    omega = np.column_stack([0.6 * s_dot, 0.3 * s_dot, 0.5 * s_dot])
    tau = np.column_stack([-12.0 + 5.0 * s, 18.0 - 3.0 * s, 4.0 - 8.0 * s])
    J_hat = np.column_stack(
        [0.12 + 0.03 * s, 0.25 - 0.05 * s, 0.22 + 0.04 * s, -0.03 - 0.01 * s, -0.02 - 0.005 * s, 0.01 - 0.02 * s]
    )
    return t, pose, theta, omega, tau, J_hat


# --------------------------------------------------------------------------- energy, Eq. 29


def test_energy_constant_torque_and_rate_is_power_times_duration():
    """tau = 2 N m at omega = 3 rad/s for 5 s spends 2 * 3 * 5 = 30 J in every motor."""
    t = np.linspace(0.0, 5.0, 11)
    energy = motor_energy(t, np.full((11, 3), 2.0), np.full((11, 3), 3.0))
    np.testing.assert_allclose(energy, [30.0, 30.0, 30.0], rtol=EXACT_RTOL)


def test_energy_counts_braking_as_spent():
    """Power +6 W falling linearly to 0 then to -6 W: E = 6 J by |.|, where the signed integral is 0."""
    t = np.array([0.0, 1.0, 2.0])
    tau = np.full((3, 1), 2.0)
    omega = np.array([[3.0], [0.0], [-3.0]])
    np.testing.assert_allclose(motor_energy(t, tau, omega), [6.0], rtol=EXACT_RTOL)
    # The same motion with the torque's sign flipped spends the same energy.
    np.testing.assert_allclose(motor_energy(t, -tau, omega), [6.0], rtol=EXACT_RTOL)


def test_energy_of_an_oscillating_rate_uses_absolute_power():
    """omega = 3 cos(2 pi t / T) at tau = 2 N m over one period T = 5 s: E = 6 * 2T/pi = 60/pi J."""
    period = 5.0
    t = np.linspace(0.0, period, 2001)
    omega = 3.0 * np.cos(2.0 * np.pi * t / period)
    tau = np.full_like(t, 2.0)
    energy = motor_energy(t, tau[:, None], omega[:, None])
    assert energy[0] == pytest.approx(60.0 / np.pi, rel=SMOOTH_QUADRATURE_RTOL)


def test_energy_is_exact_for_linear_power_on_a_non_uniform_grid():
    """Power p = t (tau = t, omega = 1) on a random grid from 0 to 5 s integrates to exactly 12.5 J."""
    rng = np.random.default_rng(7)
    t = np.concatenate([[0.0], np.sort(rng.uniform(0.0, 5.0, 30)), [5.0]])
    energy = motor_energy(t, t[:, None], np.ones((t.size, 1)))
    assert energy[0] == pytest.approx(12.5, rel=EXACT_RTOL)


def test_energy_adds_up_over_consecutive_intervals():
    """E over [0, T] equals E over [0, t_k] plus E over [t_k, T] (the rule is local)."""
    t, _, _, omega, tau, _ = cycloid_motion()
    k = 137
    whole = motor_energy(t, tau, omega)
    parts = motor_energy(t[: k + 1], tau[: k + 1], omega[: k + 1]) + motor_energy(t[k:], tau[k:], omega[k:])
    np.testing.assert_allclose(whole, parts, rtol=EXACT_RTOL)


def test_energy_motors_are_independent_columns():
    """Each motor's energy depends on its own column only."""
    t = np.linspace(0.0, 5.0, 11)
    tau = np.column_stack([np.full(11, 2.0), np.zeros(11), np.full(11, -1.0)])
    omega = np.column_stack([np.full(11, 3.0), np.full(11, 9.0), np.full(11, 4.0)])
    np.testing.assert_allclose(motor_energy(t, tau, omega), [30.0, 0.0, 20.0], rtol=EXACT_RTOL)


@pytest.mark.parametrize(
    ("t", "tau", "omega", "match"),
    [
        (np.array([0.0, 1.0, 1.0]), np.ones((3, 3)), np.ones((3, 3)), "strictly increase"),
        (np.array([0.0]), np.ones((1, 3)), np.ones((1, 3)), "at least 2"),
        (np.array([0.0, 1.0, 2.0]), np.ones((2, 3)), np.ones((3, 3)), r"tau must have shape \(3, k\)"),
        (np.array([0.0, 1.0, 2.0]), np.ones((3, 3)), np.ones((3, 2)), r"omega must have shape \(3, 3\)"),
        (np.array([0.0, 1.0, 2.0]), np.ones((3, 3)), np.array([[1, 1, 1], [1, np.nan, 1], [1, 1, 1]]), "sample 1"),
        (np.array([0.0, np.inf]), np.ones((2, 3)), np.ones((2, 3)), "finite"),
    ],
)
def test_energy_rejects_bad_input(t, tau, omega, match):
    """Bad grids, mismatched shapes and NaNs raise ParameterError naming the problem."""
    with pytest.raises(ParameterError, match=match):
        motor_energy(t, tau, omega)


# --------------------------------------------------------------------------- statistics


def test_abs_statistics_of_a_known_array():
    """|[[-3, 1], [1, -2], [2, 0]]| has max (3, 2), min (1, 0) and mean (2, 1) per column."""
    x = np.array([[-3.0, 1.0], [1.0, -2.0], [2.0, 0.0]])
    mx, mn, mean = abs_statistics(x)
    np.testing.assert_array_equal(mx, [3.0, 2.0])
    np.testing.assert_array_equal(mn, [1.0, 0.0])
    np.testing.assert_allclose(mean, [2.0, 1.0], rtol=EXACT_RTOL)


def test_abs_statistics_of_a_negative_column_are_not_its_signed_extremes():
    """For J-hat_12 in [-0.04, -0.03], |.| gives max 0.04 and min 0.03, not the signed -0.03 and -0.04."""
    x = np.linspace(-0.04, -0.03, 11)[:, None]
    stats = abs_statistics(x)
    assert stats.max[0] == pytest.approx(0.04, rel=EXACT_RTOL)
    assert stats.min[0] == pytest.approx(0.03, rel=EXACT_RTOL)
    assert stats.mean[0] == pytest.approx(0.035, rel=EXACT_RTOL)


def test_rms_of_known_columns():
    """RMS of (3, -4) is sqrt(12.5), and of (1, -1, 1, -1) is 1."""
    np.testing.assert_allclose(rms(np.array([[3.0], [-4.0]])), [math.sqrt(12.5)], rtol=EXACT_RTOL)
    np.testing.assert_allclose(rms(np.array([[1.0], [-1.0], [1.0], [-1.0]])), [1.0], rtol=EXACT_RTOL)


def test_peak_power_and_peak_torque_use_absolute_values():
    """Peak |tau omega| and peak |tau| pick negative extremes too."""
    tau = np.array([[1.0, -2.0, 3.0], [-4.0, 0.5, 1.0]])
    omega = np.array([[2.0, 2.0, -1.0], [1.0, -10.0, 1.0]])
    np.testing.assert_array_equal(peak_power(tau, omega), [4.0, 5.0, 3.0])
    np.testing.assert_array_equal(peak_torque(tau), [4.0, 2.0, 3.0])


def test_statistics_reject_one_dimensional_input():
    """A 1-D array is refused rather than guessed as one row or one column."""
    with pytest.raises(ParameterError, match=r"\(N, k\)"):
        abs_statistics(np.array([1.0, 2.0]))


# --------------------------------------------------------------------------- summary


def test_summary_has_exactly_the_documented_keys():
    """The summary's keys and nesting are those of summary.json, in order."""
    summary = summarize(*cycloid_motion(), parameters=Parameters(), working_mode=PAPER_MODE)
    assert list(summary) == [
        "parameters",
        "working_mode",
        "samples",
        "torque",
        "energy",
        "inertia",
        "theta_range",
        "omega_max",
        "peak_power",
        "rms_torque",
    ]
    assert list(summary["torque"]) == ["tau1", "tau2", "tau3"]
    assert all(list(v) == ["max", "min", "mean"] for v in summary["torque"].values())
    assert list(summary["energy"]) == ["E1", "E2", "E3", "total"]
    assert list(summary["inertia"]) == list(J_HAT_NAMES) == ["J11", "J22", "J33", "J12", "J13", "J23"]
    assert all(list(v) == ["max", "min", "mean"] for v in summary["inertia"].values())
    assert list(summary["theta_range"]) == ["theta1", "theta2", "theta3"]
    assert list(summary["omega_max"]) == ["omega1", "omega2", "omega3"]
    assert list(summary["peak_power"]) == ["P1", "P2", "P3"]
    assert list(summary["rms_torque"]) == ["tau1", "tau2", "tau3"]
    assert summary["working_mode"] == "RRR"
    assert summary["parameters"]["b1"] == Parameters().b1
    assert summary["samples"] == 401


def _leaves(obj):
    """Yield every leaf value of nested dicts and lists."""
    if isinstance(obj, dict):
        for value in obj.values():
            yield from _leaves(value)
    elif isinstance(obj, list):
        for value in obj:
            yield from _leaves(value)
    else:
        yield obj


def test_summary_holds_plain_json_values_and_round_trips():
    """Every leaf is a plain Python float/int/str (no numpy type), and JSON round-trips it unchanged."""
    summary = summarize(*cycloid_motion(), parameters={"b1": 0.22}, working_mode="RRR")
    for leaf in _leaves(summary):
        assert type(leaf) in (float, int, str), f"{leaf!r} is a {type(leaf).__name__}"
    assert json.loads(json.dumps(summary, allow_nan=False)) == summary


def test_summary_values_match_direct_computation():
    """Summary entries equal the statistics computed by hand from the same arrays."""
    t, pose, theta, omega, tau, J_hat = cycloid_motion()
    summary = summarize(t, pose, theta, omega, tau, J_hat)
    assert "parameters" not in summary and "working_mode" not in summary
    energy = motor_energy(t, tau, omega)
    for i in range(3):
        name = f"tau{i + 1}"
        assert summary["torque"][name]["max"] == np.abs(tau[:, i]).max()
        assert summary["torque"][name]["min"] == np.abs(tau[:, i]).min()
        assert summary["torque"][name]["mean"] == pytest.approx(np.abs(tau[:, i]).mean(), rel=EXACT_RTOL)
        assert summary["energy"][f"E{i + 1}"] == energy[i]
        assert summary["theta_range"][f"theta{i + 1}"] == [theta[:, i].min(), theta[:, i].max()]
        assert summary["omega_max"][f"omega{i + 1}"] == np.abs(omega[:, i]).max()
    assert summary["energy"]["total"] == pytest.approx(energy.sum(), rel=EXACT_RTOL)
    # tau3 = 4 - 8 s changes sign: its min |tau| is near 0, not its signed minimum -4.
    assert summary["torque"]["tau3"]["min"] < 0.1


def test_summary_inertia_stats_are_of_absolute_values():
    """J-hat_12 and J-hat_13 are negative: their stats are positive, max |.| at the most negative sample."""
    t, pose, theta, omega, tau, J_hat = cycloid_motion()
    summary = summarize(t, pose, theta, omega, tau, J_hat)
    for k, name in enumerate(J_HAT_NAMES):
        entry = summary["inertia"][name]
        assert 0.0 <= entry["min"] <= entry["mean"] <= entry["max"]
        assert entry["max"] == np.abs(J_hat[:, k]).max()
    assert summary["inertia"]["J12"]["max"] == pytest.approx(0.04, rel=EXACT_RTOL)
    assert summary["inertia"]["J12"]["min"] == pytest.approx(0.03, rel=EXACT_RTOL)


def test_summary_checks_the_pose_shape():
    """A pose of the wrong shape is refused, though the pose is not summarised."""
    t, pose, theta, omega, tau, J_hat = cycloid_motion()
    with pytest.raises(ParameterError, match="pose"):
        summarize(t, pose[:, :2], theta, omega, tau, J_hat)


def test_summary_rejects_j_hat_with_wrong_columns():
    """J-hat entries must have the 6 columns J11, J22, J33, J12, J13, J23."""
    t, pose, theta, omega, tau, J_hat = cycloid_motion()
    with pytest.raises(ParameterError, match=r"J_hat_entries must have shape \(401, 6\)"):
        summarize(t, pose, theta, omega, tau, J_hat[:, :5])


def test_motor_report_is_immutable():
    """A MotorReport cannot be changed, neither its fields nor its arrays."""
    t, _, theta, omega, tau, J_hat = cycloid_motion()
    report = motor_report(t, theta, omega, tau, J_hat)
    assert isinstance(report, MotorReport)
    with pytest.raises(dataclasses.FrozenInstanceError):
        report.energy_total = 0.0  # type: ignore[misc]
    with pytest.raises(ValueError):
        report.energy[0] = 0.0


# --------------------------------------------------------------------------- tables


def test_tables_show_titles_units_and_values():
    """The text names each table and unit, and shows every entry's values."""
    summary = summarize(*cycloid_motion(), working_mode="RRR")
    text = format_tables(summary)
    for needle in ("Table 1", "Table 2", "Eq. 29", "[N m]", "[J]", "[kg m^2]", "[rad]", "[rad/s]", "total", "RRR"):
        assert needle in text, needle
    for name in ("tau1", "tau2", "tau3", "E1", "E2", "E3", *J_HAT_NAMES, "theta1", "theta2", "theta3"):
        assert re.search(rf"^{name}\s", text, flags=re.MULTILINE), name
    # The energy total reads back to TABLE_DIGITS_RTOL: the table shows 6 significant digits.
    shown = [line.split()[1] for line in text.splitlines() if line.startswith("total")]
    assert len(shown) == 1
    assert float(shown[0]) == pytest.approx(summary["energy"]["total"], rel=TABLE_DIGITS_RTOL)


def test_tables_align_the_decimal_points():
    """Within each table, every column's decimal points sit at the same character position."""
    text = format_tables(summarize(*cycloid_motion()))
    blocks = [b for b in text.split("\n\n") if "---" in b]
    assert len(blocks) == 4  # Table 1, energies, Table 2, joint ranges
    for block in blocks:
        rows = [line for line in block.splitlines() if re.match(r"^\w+\s+-?\d+\.\d", line)]
        assert rows, block
        dots = {tuple(m.start() for m in re.finditer(r"\.", row)) for row in rows if row.split()[0] != "total"}
        assert len(dots) == 1, block


def test_tables_read_back_from_json_are_the_same():
    """A summary written to JSON and read back formats identically."""
    summary = summarize(*cycloid_motion())
    assert format_tables(json.loads(json.dumps(summary))) == format_tables(summary)


def test_tables_reject_an_incomplete_summary():
    """A summary without its torque section raises ParameterError naming the missing key."""
    summary = summarize(*cycloid_motion())
    del summary["torque"]
    with pytest.raises(ParameterError, match="'torque'"):
        format_tables(summary)


# --------------------------------------------------------------------------- streaming


def test_streamed_statistics_equal_those_of_the_whole_motion():
    """MotionStatistics fed in uneven chunks (one of a single sample) gives motor_report's numbers:
    the trapezoid carries across chunk boundaries, and max/min/mean/RMS combine exactly up to rounding."""
    from rrc_rrs_pin.rrc_rrs.analysis import MotionStatistics

    t, _, theta, omega, tau, J_hat = cycloid_motion()
    t = t + 0.01 * np.sin(t)  # a non-uniform grid, still increasing
    whole = motor_report(t, theta, omega, tau, J_hat)
    streamed = MotionStatistics()
    for a, b in ((0, 1), (1, 150), (150, 151), (151, 401)):
        streamed.update(t[a:b], theta[a:b], omega[a:b], tau[a:b], J_hat[a:b])
    report = streamed.report()
    assert report.samples == whole.samples == 401
    for name in ("energy", "theta_min", "theta_max", "omega_max", "peak_power", "rms_torque"):
        np.testing.assert_allclose(getattr(report, name), getattr(whole, name), rtol=1e-13)
    for stats, reference in ((report.torque, whole.torque), (report.inertia, whole.inertia)):
        for got, expected in zip(stats, reference):
            np.testing.assert_allclose(got, expected, rtol=1e-13)
    # Eq. 29 independently: a plain trapezoid sum over the whole grid.
    power = np.abs(tau * omega)
    np.testing.assert_allclose(report.energy, np.sum(0.5 * (power[1:] + power[:-1]) * np.diff(t)[:, None], axis=0), rtol=1e-12)


def test_streamed_statistics_refuse_time_going_back():
    """A chunk that starts before the previous one ended is a ParameterError naming the times."""
    from rrc_rrs_pin.rrc_rrs.analysis import MotionStatistics

    t, _, theta, omega, tau, J_hat = cycloid_motion()
    streamed = MotionStatistics()
    streamed.update(t[:10], theta[:10], omega[:10], tau[:10], J_hat[:10])
    with pytest.raises(ParameterError, match="strictly increase"):
        streamed.update(t[5:15], theta[5:15], omega[5:15], tau[5:15], J_hat[5:15])
    with pytest.raises(ParameterError, match="at least 2 samples"):
        MotionStatistics().report()
