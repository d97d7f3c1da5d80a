"""Energy, torque and inertia statistics, and the paper's tables as text.

Everything here works on plain numpy time series sampled at times t (N,):
joint angles theta (N, 3) [rad], rates omega (N, 3) [rad/s], driving torques
tau (N, 3) [N m], and the six distinct entries of the generalized inertia
J-hat = G^T M G in theta coordinates (Eq. 25), in the column order of
:data:`J_HAT_NAMES`: J11, J22, J33, J12, J13, J23 [kg m^2].

The paper's Table 1 and Table 2 report max, min and mean of the *absolute*
values: J-hat_12 and J-hat_13 are negative along the example, so their
signed extremes would be swapped. :func:`abs_statistics` computes those, and
:func:`summarize` assembles everything into the JSON-ready dict that the
command line writes as ``summary.json``; :func:`format_tables` prints it.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any, NamedTuple

import numpy as np

from ..errors import ParameterError

__all__ = [
    "J_HAT_NAMES",
    "AbsStats",
    "MotionStatistics",
    "MotorReport",
    "abs_statistics",
    "as_samples",
    "as_time",
    "format_tables",
    "motor_energy",
    "motor_report",
    "peak_power",
    "peak_torque",
    "rms",
    "summarize",
    "summary_of",
]

N_MOTORS = 3
"""The actuated joints theta1..3."""

J_HAT_NAMES = ("J11", "J22", "J33", "J12", "J13", "J23")
"""Column order of the J-hat entries (N, 6): the diagonal first, then the upper triangle."""


# --------------------------------------------------------------------------- input checks


def as_time(t: Any) -> np.ndarray:
    """Check and return a time grid.

    Args:
        t: sample times (N,) [s], N >= 2, finite and strictly increasing.

    Returns:
        t as a float64 array (N,).

    Raises:
        ParameterError: when t is not 1-D, has fewer than 2 samples, is not
            finite or does not strictly increase.
    """
    t = np.asarray(t, dtype=float)
    if t.ndim != 1 or t.size < 2:
        raise ParameterError(f"time t must be a 1-D array of at least 2 samples, got shape {t.shape}")
    if not np.all(np.isfinite(t)):
        k = int(np.argmax(~np.isfinite(t)))
        raise ParameterError(f"time t holds {t[k]!r} at sample {k}; times must be finite")
    steps = np.diff(t)
    if np.any(steps <= 0.0):
        k = int(np.argmax(steps <= 0.0))
        raise ParameterError(
            f"time t must strictly increase, but t[{k}] = {t[k]!r} and t[{k + 1}] = {t[k + 1]!r}"
        )
    return t


def as_samples(x: Any, name: str, n_samples: int | None = None, n_columns: int | None = None) -> np.ndarray:
    """Check and return a 2-D series of samples, one row per time.

    Args:
        x: the samples (N, k); finite.
        name: what x is, for error messages, e.g. "tau".
        n_samples: the required N, or None for any N >= 1.
        n_columns: the required k, or None for any k >= 1.

    Returns:
        x as a float64 array (N, k).

    Raises:
        ParameterError: on a wrong shape or a non-finite value (naming the
            sample and column).
    """
    x = np.asarray(x, dtype=float)
    rows = "N" if n_samples is None else str(n_samples)
    cols = "k" if n_columns is None else str(n_columns)
    if (
        x.ndim != 2
        or x.shape[0] < 1
        or x.shape[1] < 1
        or (n_samples is not None and x.shape[0] != n_samples)
        or (n_columns is not None and x.shape[1] != n_columns)
    ):
        raise ParameterError(f"{name} must have shape ({rows}, {cols}), got {x.shape}")
    bad = np.argwhere(~np.isfinite(x))
    if bad.size:
        row, col = bad[0]
        raise ParameterError(
            f"{name} holds {x[row, col]!r} at sample {row}, column {col} ({len(bad)} non-finite value(s)); "
            "the series must be finite, check the computation that produced it"
        )
    return x


# --------------------------------------------------------------------------- statistics


class AbsStats(NamedTuple):
    """Max, min and mean of |x| per column, each (k,) in the unit of x."""

    max: np.ndarray
    min: np.ndarray
    mean: np.ndarray


def abs_statistics(x: Any) -> AbsStats:
    """Return max, min and mean of the absolute values of each column.

    This is what Table 1 (|tau_i|) and Table 2 (|J-hat_ij|) report. The mean
    is the plain sample mean, which on the paper's uniform time grid is the
    time average up to the half-weight of the two end samples.

    Args:
        x: samples (N, k), in any unit.

    Returns:
        AbsStats(max, min, mean), each (k,) in the unit of x. It unpacks as a
        tuple: ``mx, mn, mean = abs_statistics(x)``.

    Raises:
        ParameterError: when x is not a finite (N, k) array.
    """
    a = np.abs(as_samples(x, "x"))
    return AbsStats(a.max(axis=0), a.min(axis=0), a.mean(axis=0))


def rms(x: Any) -> np.ndarray:
    """Return the root mean square of each column, sqrt(mean(x^2)).

    Args:
        x: samples (N, k), in any unit.

    Returns:
        RMS per column (k,), in the unit of x.

    Raises:
        ParameterError: when x is not a finite (N, k) array.
    """
    x = as_samples(x, "x")
    return np.sqrt(np.mean(x * x, axis=0))


def peak_torque(tau: Any) -> np.ndarray:
    """Return max |tau_i| over the samples, per motor.

    Args:
        tau: driving torques (N, k) [N m].

    Returns:
        Peak torque per motor (k,) [N m].

    Raises:
        ParameterError: when tau is not a finite (N, k) array.
    """
    return np.abs(as_samples(tau, "tau")).max(axis=0)


def _power(tau: Any, omega: Any) -> np.ndarray:
    """Return the mechanical power tau_i * omega_i (N, k) [W], after checking both shapes match."""
    tau = as_samples(tau, "tau")
    omega = as_samples(omega, "omega", *tau.shape)
    return tau * omega


def peak_power(tau: Any, omega: Any) -> np.ndarray:
    """Return max |tau_i omega_i| over the samples, per motor.

    Args:
        tau: driving torques (N, k) [N m].
        omega: actuated joint rates (N, k) [rad/s].

    Returns:
        Peak mechanical power per motor (k,) [W].

    Raises:
        ParameterError: when the arrays are not finite or their shapes differ.
    """
    return np.abs(_power(tau, omega)).max(axis=0)


def motor_energy(t: Any, tau: Any, omega: Any) -> np.ndarray:
    """Return the energy each motor spends, Eq. 29: E_i = integral of |tau_i omega_i| dt.

    The absolute value counts braking (negative power) as spent energy too,
    as the paper does: a motor is assumed not to recover energy.

    Args:
        t: sample times (N,) [s], strictly increasing.
        tau: driving torques (N, k) [N m].
        omega: actuated joint rates (N, k) [rad/s].

    Returns:
        Energy per motor (k,) [J].

    Raises:
        ParameterError: when t is not a valid time grid, or the arrays are
            not finite or do not have shape (N, k) with matching N.
    """
    t = as_time(t)
    tau = as_samples(tau, "tau", n_samples=t.size)
    power = np.abs(_power(tau, omega))
    # Trapezoid rather than Simpson: it is exact for a piecewise-linear
    # integrand and, being a positive-weight rule on |p| >= 0, it can never
    # undershoot or go negative at the kinks |.| puts where the power changes
    # sign, where Simpson's smooth-parabola assumption breaks. It also takes
    # any (non-uniform) grid and any N, and is second-order accurate.
    return np.trapezoid(power, x=t, axis=0)


# --------------------------------------------------------------------------- the report


@dataclasses.dataclass(frozen=True)
class MotorReport:
    """The paper's section-4 figures of merit for one motion, per motor and per J-hat entry.

    Attributes:
        samples: number of samples N.
        torque: max, min, mean of |tau_i|, each (3,) [N m] (Table 1).
        energy: E_i per motor (3,) [J] (Eq. 29).
        energy_total: E_1 + E_2 + E_3 [J].
        inertia: max, min, mean of |J-hat_ij|, each (6,) in the order of
            :data:`J_HAT_NAMES` [kg m^2] (Table 2).
        theta_min, theta_max: range of each theta_i (3,) [rad].
        omega_max: max |omega_i| (3,) [rad/s].
        peak_power: max |tau_i omega_i| (3,) [W].
        rms_torque: RMS of tau_i (3,) [N m].
    """

    samples: int
    torque: AbsStats
    energy: np.ndarray
    energy_total: float
    inertia: AbsStats
    theta_min: np.ndarray
    theta_max: np.ndarray
    omega_max: np.ndarray
    peak_power: np.ndarray
    rms_torque: np.ndarray

    def to_dict(self) -> dict[str, Any]:
        """Return the report as plain JSON-ready dicts of floats, keyed as in ``summary.json``."""
        m = range(1, N_MOTORS + 1)

        def stats(s: AbsStats, names: list[str]) -> dict[str, dict[str, float]]:
            return {
                name: {"max": float(s.max[k]), "min": float(s.min[k]), "mean": float(s.mean[k])}
                for k, name in enumerate(names)
            }

        energy = {f"E{i}": float(e) for i, e in zip(m, self.energy)}
        energy["total"] = float(self.energy_total)
        return {
            "torque": stats(self.torque, [f"tau{i}" for i in m]),
            "energy": energy,
            "inertia": stats(self.inertia, list(J_HAT_NAMES)),
            "theta_range": {
                f"theta{i}": [float(lo), float(hi)] for i, lo, hi in zip(m, self.theta_min, self.theta_max)
            },
            "omega_max": {f"omega{i}": float(w) for i, w in zip(m, self.omega_max)},
            "peak_power": {f"P{i}": float(p) for i, p in zip(m, self.peak_power)},
            "rms_torque": {f"tau{i}": float(r) for i, r in zip(m, self.rms_torque)},
        }


def _frozen(a: np.ndarray) -> np.ndarray:
    """Return a read-only copy, so a frozen report cannot be changed through its arrays."""
    a = np.array(a, dtype=float)
    a.flags.writeable = False
    return a


class MotionStatistics:
    """The figures of merit of a motion given chunk by chunk, in memory independent of its length.

    Each :meth:`update` takes the next samples; :meth:`report` gives the same
    MotorReport as :func:`motor_report` of the whole series, up to rounding
    (sums are accumulated per chunk; the trapezoid of Eq. 29 carries the last
    sample of a chunk into the next).
    """

    def __init__(self) -> None:
        self._n = 0
        self._last: tuple[float, np.ndarray] | None = None  # (t, |power|) of the last sample
        self._energy = np.zeros(N_MOTORS)
        self._tau = _AbsAccumulator(N_MOTORS)
        self._inertia = _AbsAccumulator(len(J_HAT_NAMES))
        self._theta_min = np.full(N_MOTORS, np.inf)
        self._theta_max = np.full(N_MOTORS, -np.inf)
        self._omega_max = np.zeros(N_MOTORS)
        self._power_max = np.zeros(N_MOTORS)
        self._tau_squares = np.zeros(N_MOTORS)

    def update(self, t: Any, theta: Any, omega: Any, tau: Any, J_hat_entries: Any) -> None:
        """Add the next samples: t (n,) [s], after the previous chunk's; the others as in :func:`motor_report`.

        Raises:
            ParameterError: an array of the wrong shape or not finite, or
                times that do not increase from the previous chunk on.
        """
        t = np.atleast_1d(np.asarray(t, dtype=float))
        if self._last is not None:
            as_time(np.concatenate([[self._last[0]], t]))
        elif t.size > 1:
            as_time(t)
        n = t.size
        theta = as_samples(theta, "theta", n, N_MOTORS)
        omega = as_samples(omega, "omega", n, N_MOTORS)
        tau = as_samples(tau, "tau", n, N_MOTORS)
        J_hat_entries = as_samples(J_hat_entries, "J_hat_entries", n, len(J_HAT_NAMES))
        power = np.abs(tau * omega)
        if self._last is not None:
            self._energy += np.trapezoid(np.vstack([self._last[1], power]), x=np.concatenate([[self._last[0]], t]), axis=0)
        elif n > 1:
            self._energy += np.trapezoid(power, x=t, axis=0)
        self._last = (float(t[-1]), power[-1])
        self._n += n
        self._tau.update(tau)
        self._inertia.update(J_hat_entries)
        self._theta_min = np.minimum(self._theta_min, theta.min(axis=0))
        self._theta_max = np.maximum(self._theta_max, theta.max(axis=0))
        self._omega_max = np.maximum(self._omega_max, np.abs(omega).max(axis=0))
        self._power_max = np.maximum(self._power_max, power.max(axis=0))
        self._tau_squares += np.sum(tau * tau, axis=0)

    def report(self) -> MotorReport:
        """The MotorReport of every sample so far.

        Raises:
            ParameterError: with fewer than 2 samples.
        """
        if self._n < 2:
            raise ParameterError(f"a motion report needs at least 2 samples, got {self._n}")
        return MotorReport(
            samples=self._n,
            torque=self._tau.stats(self._n),
            energy=_frozen(self._energy),
            energy_total=float(self._energy.sum()),
            inertia=self._inertia.stats(self._n),
            theta_min=_frozen(self._theta_min),
            theta_max=_frozen(self._theta_max),
            omega_max=_frozen(self._omega_max),
            peak_power=_frozen(self._power_max),
            rms_torque=_frozen(np.sqrt(self._tau_squares / self._n)),
        )


class _AbsAccumulator:
    """Running max, min and sum of |x| per column."""

    def __init__(self, columns: int) -> None:
        self.max = np.zeros(columns)
        self.min = np.full(columns, np.inf)
        self.sum = np.zeros(columns)

    def update(self, x: np.ndarray) -> None:
        a = np.abs(x)
        self.max = np.maximum(self.max, a.max(axis=0))
        self.min = np.minimum(self.min, a.min(axis=0))
        self.sum += a.sum(axis=0)

    def stats(self, n: int) -> AbsStats:
        return AbsStats(_frozen(self.max), _frozen(self.min), _frozen(self.sum / n))


def motor_report(t: Any, theta: Any, omega: Any, tau: Any, J_hat_entries: Any) -> MotorReport:
    """Compute the figures of merit of one sampled motion.

    Args:
        t: sample times (N,) [s], strictly increasing.
        theta: actuated joint angles (N, 3) [rad].
        omega: actuated joint rates (N, 3) [rad/s].
        tau: driving torques (N, 3) [N m].
        J_hat_entries: signed J-hat entries (N, 6) [kg m^2], columns
            J11, J22, J33, J12, J13, J23.

    Returns:
        The MotorReport.

    Raises:
        ParameterError: when an array has the wrong shape or is not finite.
    """
    statistics = MotionStatistics()
    statistics.update(as_time(t), theta, omega, tau, J_hat_entries)
    return statistics.report()


def _parameters_dict(parameters: Any) -> dict[str, Any]:
    """Return parameters as a plain dict, from a Parameters object, another dataclass or a mapping."""
    if hasattr(parameters, "to_dict"):
        return dict(parameters.to_dict())
    if dataclasses.is_dataclass(parameters) and not isinstance(parameters, type):
        return dataclasses.asdict(parameters)
    if isinstance(parameters, Mapping):
        return dict(parameters)
    raise ParameterError(
        f"parameters must be a Parameters object or a mapping, got {type(parameters).__name__}"
    )


def summarize(
    t: Any,
    pose: Any,
    theta: Any,
    omega: Any,
    tau: Any,
    J_hat_entries: Any,
    *,
    parameters: Any | None = None,
    working_mode: Any | None = None,
) -> dict[str, Any]:
    """Return the JSON-ready summary of one motion, as written to ``summary.json``.

    The keys, in order: "parameters" and "working_mode" (only when given),
    "samples", "torque" {"tau1": {"max", "min", "mean"}, ...} over |tau_i|
    [N m], "energy" {"E1", "E2", "E3", "total"} [J], "inertia"
    {"J11": {"max", "min", "mean"}, ...} over |J-hat_ij| [kg m^2],
    "theta_range" {"theta1": [min, max], ...} [rad], "omega_max"
    {"omega1", ...} of |omega_i| [rad/s], "peak_power" {"P1", "P2", "P3"}
    [W] and "rms_torque" {"tau1", ...} [N m]. All values are plain floats.

    Args:
        t: sample times (N,) [s], strictly increasing.
        pose: platform pose (N, 3): x_p [m], z_p [m], gamma [rad]. It is
            checked (shape, finiteness) but not summarised: the paper
            tabulates no pose statistics.
        theta: actuated joint angles (N, 3) [rad].
        omega: actuated joint rates (N, 3) [rad/s].
        tau: driving torques (N, 3) [N m].
        J_hat_entries: signed J-hat entries (N, 6) [kg m^2], columns
            J11, J22, J33, J12, J13, J23.
        parameters: the mechanism's parameters (a
            :class:`~rrc_rrs_pin.rrc_rrs.parameters.Parameters` or a mapping), or None
            to leave the key out.
        working_mode: the working mode (e.g. a WorkingMode or "RRR"), stored
            as its name via ``str``, or None to leave the key out.

    Returns:
        The summary dict.

    Raises:
        ParameterError: when an array has the wrong shape or is not finite,
            or parameters is of an unsupported type.
    """
    t = as_time(t)
    as_samples(pose, "pose", t.size, 3)
    return summary_of(motor_report(t, theta, omega, tau, J_hat_entries), parameters=parameters, working_mode=working_mode)


def summary_of(report: MotorReport, *, parameters: Any | None = None, working_mode: Any | None = None) -> dict[str, Any]:
    """The summary dict of :func:`summarize` from a report, e.g. one of :class:`MotionStatistics`."""
    summary: dict[str, Any] = {}
    if parameters is not None:
        summary["parameters"] = _parameters_dict(parameters)
    if working_mode is not None:
        summary["working_mode"] = str(working_mode)
    summary["samples"] = report.samples
    summary.update(report.to_dict())
    return summary


# --------------------------------------------------------------------------- tables


def _section(summary: Mapping[str, Any], key: str) -> Mapping[str, Any]:
    """Return summary[key], or raise a ParameterError naming the missing key."""
    try:
        section = summary[key]
    except KeyError:
        raise ParameterError(
            f"summary has no '{key}' section (has: {', '.join(map(str, summary))}); build it with summarize()"
        ) from None
    if not isinstance(section, Mapping):
        raise ParameterError(f"summary['{key}'] must be a mapping, got {type(section).__name__}")
    return section


SIGNIFICANT_DIGITS = 6
"""Significant digits of the largest value of each table; the others share its decimals."""


def _table(title: str, header: list[str], rows: list[tuple[str, list[float | None]]]) -> list[str]:
    """Lay out a titled table of numbers with one shared number of decimals, so points line up.

    The decimals give the table's largest |value| SIGNIFICANT_DIGITS
    significant digits; a None cell stays blank.
    """
    values = [abs(float(v)) for _, cells in rows for v in cells if v is not None]
    largest = max(values, default=0.0)
    if largest > 0.0:
        decimals = min(12, max(0, SIGNIFICANT_DIGITS - 1 - int(np.floor(np.log10(largest)))))
    else:
        decimals = SIGNIFICANT_DIGITS
    text = [[label] + ["" if v is None else f"{float(v):.{decimals}f}" for v in cells] for label, cells in rows]
    widths = [max(len(r[c]) for r in [header, *text]) for c in range(len(header))]

    def line(cells: list[str]) -> str:
        first = cells[0].ljust(widths[0])
        rest = [cell.rjust(width) for cell, width in zip(cells[1:], widths[1:])]
        return "  ".join([first, *rest]).rstrip()

    rule = "-" * len(line(header))
    return [title, rule, line(header), rule, *(line(r) for r in text), rule]


def format_tables(summary: Mapping[str, Any]) -> str:
    """Return the paper's tables as aligned plain text, units shown.

    The text holds, in order: Table 1 (max, min, mean of |tau_i| [N m]); the
    energies E_i of Eq. 29 and their total [J]; Table 2 (max, min, mean of
    |J-hat_ij| [kg m^2]); and the range of each theta_i [rad] with the
    max |omega_i| [rad/s]. Peak power [W] and RMS torque [N m] follow when
    the summary has them.

    Args:
        summary: a dict as returned by :func:`summarize` (or read back from
            ``summary.json``).

    Returns:
        The tables, lines joined by newlines, ending with a newline.

    Raises:
        ParameterError: when a required section or entry is missing.
    """
    torque = _section(summary, "torque")
    energy = _section(summary, "energy")
    inertia = _section(summary, "inertia")
    theta_range = _section(summary, "theta_range")
    omega_max = _section(summary, "omega_max")
    peak = summary.get("peak_power")
    rms_torque = summary.get("rms_torque")

    try:
        lines: list[str] = []
        context = []
        if "working_mode" in summary:
            context.append(f"working mode {summary['working_mode']}")
        if "samples" in summary:
            context.append(f"{summary['samples']} samples")
        if context:
            lines += [", ".join(context), ""]

        rows = [(name, [s["max"], s["min"], s["mean"]]) for name, s in torque.items()]
        header = ["motor", "max |tau| [N m]", "min |tau| [N m]", "mean |tau| [N m]"]
        if isinstance(rms_torque, Mapping):
            header.append("RMS tau [N m]")
            rows = [(name, cells + [rms_torque[name]]) for (name, cells) in rows]
        lines += _table("Table 1. Driving torques |tau_i| (statistics of absolute values)", header, rows)

        energy_names = [k for k in energy if k != "total"]
        peaks = list(peak.values()) if isinstance(peak, Mapping) else None
        rows = [(name, [energy[name]] + ([peaks[k]] if peaks else [])) for k, name in enumerate(energy_names)]
        rows.append(("total", [energy["total"]] + ([None] if peaks else [])))
        header = ["motor", "energy [J]"] + (["peak power [W]"] if peaks else [])
        lines += [""] + _table("Energy per motor, Eq. 29: E_i = integral of |tau_i omega_i| dt", header, rows)

        rows = [(name, [s["max"], s["min"], s["mean"]]) for name, s in inertia.items()]
        header = ["entry", "max [kg m^2]", "min [kg m^2]", "mean [kg m^2]"]
        title = "Table 2. Generalized inertia |J-hat_ij| in theta coordinates, Eq. 25 (absolute values)"
        lines += [""] + _table(title, header, rows)

        omegas = list(omega_max.values())
        rows = [(name, [lo, hi, omegas[k]]) for k, (name, (lo, hi)) in enumerate(theta_range.items())]
        header = ["joint", "min theta [rad]", "max theta [rad]", "max |omega| [rad/s]"]
        lines += [""] + _table("Actuated joints: range of theta_i and peak rate |omega_i|", header, rows)
    except (KeyError, IndexError, TypeError, ValueError) as error:
        raise ParameterError(
            f"summary is malformed ({type(error).__name__}: {error}); build it with summarize()"
        ) from None
    return "\n".join(lines) + "\n"
