"""The paper's figures 2 to 6 as PNG files, drawn with matplotlib's Agg renderer.

Each figure has a builder that returns a :class:`matplotlib.figure.Figure`
(``pose_figure``, ``theta_figure``, ...) and a writer that saves it to a PNG
atomically (``plot_platform_pose``, ``plot_theta``, ...), through
:func:`rrc_rrs_pin.outputs.atomic_open`. :func:`write_all_figures` writes all
five under fixed names; :class:`FigureProcess` writes them from a process
forked before matplotlib is imported, so that importing it overlaps the
caller's own work (the command line's computation).

Figures are built on a bare :class:`~matplotlib.figure.Figure` with its own
:class:`~matplotlib.backends.backend_agg.FigureCanvasAgg`, never through
``pyplot``: nothing here selects a global backend, opens a window, or keeps
figures alive in pyplot's registry, so importing this module changes nothing
for a user's own plotting.

They are drawn cheaply: fixed margins instead of the constrained layout
(which measures every text several times and cost half the run), and
symbols in plain Unicode (θ₁, τ₂, Ĵ₁₂) rather than mathtext, which matplotlib
would parse and lay out for each label.
"""

from __future__ import annotations

import contextlib
import logging
import os
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..rrc_rrs.analysis import J_HAT_NAMES, as_samples, as_time
from ..errors import OutputError
from ..outputs import atomic_open, ensure_directory

if TYPE_CHECKING:  # matplotlib is imported when the first figure is made, not with this module
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

logger = logging.getLogger(__name__)

__all__ = [
    "DPI",
    "FIGURE_FILES",
    "FIGURE_SIZE",
    "FigureProcess",
    "inertia_figure",
    "omega_figure",
    "plot_inertia",
    "plot_omega",
    "plot_platform_pose",
    "plot_theta",
    "plot_torque",
    "pose_figure",
    "save_figure",
    "theta_figure",
    "torque_figure",
    "write_all_figures",
]

FIGURE_SIZE = (8.0, 4.5)
"""Figure size [in]: 16:9, readable on a screen and in a report."""

DPI = 150
"""Resolution [dots per inch]; with FIGURE_SIZE it gives 1200 x 675 pixels."""

FIGURE_FILES = {
    "pose": "fig2_platform_pose.png",
    "theta": "fig3_theta.png",
    "omega": "fig4_omega.png",
    "torque": "fig5_torque.png",
    "inertia": "fig6_inertia.png",
}
"""The file name of each figure written by :func:`write_all_figures`."""

_MOTOR_COLOURS = ("tab:blue", "tab:orange", "tab:green")
_MOTOR_STYLES = ("-", "--", "-.")


_MARGINS = {"left": 0.115, "right": 0.85, "bottom": 0.11, "top": 0.9, "hspace": 0.1}
"""Axes box as fractions of the figure: room for two-line y labels on the left, the legend on the right."""

_SUBSCRIPTS = str.maketrans("0123456789", "₀₁₂₃₄₅₆₇₈₉")


def _sub(symbol: str, index: int | str) -> str:
    """A symbol with a Unicode subscript, e.g. _sub("θ", 1) = "θ₁"."""
    return symbol + str(index).translate(_SUBSCRIPTS)


def _new_figure(nrows: int = 1) -> tuple[Figure, list[Axes]]:
    """Return a figure with its own Agg canvas and ``nrows`` stacked axes sharing the time axis."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    figure = Figure(figsize=FIGURE_SIZE, dpi=DPI)
    figure.subplots_adjust(**_MARGINS)
    FigureCanvasAgg(figure)
    axes = figure.subplots(nrows, 1, sharex=True, squeeze=False)[:, 0]
    for ax in axes:
        ax.grid(True, alpha=0.4)
    axes[-1].set_xlabel("time t [s]")
    return figure, list(axes)


def _finish(ax: Axes, t: np.ndarray, *, legend: bool = True) -> None:
    """Fit the time axis to the samples and place the legend outside, right of the axes.

    Outside, the legend can never hide a curve, whatever the data; the
    right margin of :data:`_MARGINS` leaves room for it.
    """
    ax.set_xlim(t[0], t[-1])
    if legend:
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)


def _plot_motors(ax: Axes, t: np.ndarray, x: np.ndarray, symbol: str) -> None:
    """Plot the three motor columns of x with symbol₁..₃ in the legend, e.g. symbol = "θ"."""
    for i in range(x.shape[1]):
        ax.plot(t, x[:, i], _MOTOR_STYLES[i], color=_MOTOR_COLOURS[i], lw=1.6, label=_sub(symbol, i + 1))


def _series(t: Any, x: Any, name: str, n_columns: int) -> tuple[np.ndarray, np.ndarray]:
    """Check a time grid (N,) and its samples (N, n_columns)."""
    t = as_time(t)
    return t, as_samples(x, name, t.size, n_columns)


def pose_figure(t: Any, pose: Any) -> Figure:
    """Build Fig. 2: the platform pose x_p, z_p and gamma against time.

    x_p and z_p share the top panel in millimetres; gamma has the bottom
    panel in radians, with its degrees on a secondary axis.

    Args:
        t: sample times (N,) [s].
        pose: platform pose (N, 3): x_p [m], z_p [m], gamma [rad].

    Returns:
        The figure.

    Raises:
        ParameterError: on a bad time grid or a wrong shape or non-finite value.
    """
    t, pose = _series(t, pose, "pose", 3)
    figure, (top, bottom) = _new_figure(2)
    figure.suptitle("Fig. 2  Platform pose against time")
    top.plot(t, 1e3 * pose[:, 0], "-", color="tab:blue", lw=1.6, label="xₚ")
    top.plot(t, 1e3 * pose[:, 1], "--", color="tab:red", lw=1.6, label="zₚ")
    top.set_ylabel("position [mm]")
    _finish(top, t)
    bottom.plot(t, pose[:, 2], "-", color="tab:purple", lw=1.6, label="γ")
    bottom.set_ylabel("rotation about X, γ [rad]")
    degrees = bottom.secondary_yaxis("right", functions=(np.rad2deg, np.deg2rad))
    degrees.set_ylabel("γ [deg]")
    # One curve, named by its axis labels: a legend would only collide with
    # the degree axis on the right.
    _finish(bottom, t, legend=False)
    return figure


def theta_figure(t: Any, theta: Any) -> Figure:
    """Build Fig. 3: the actuated joint angles theta_1..3 against time.

    Args:
        t: sample times (N,) [s].
        theta: actuated joint angles (N, 3) [rad].

    Returns:
        The figure.

    Raises:
        ParameterError: on a bad time grid or a wrong shape or non-finite value.
    """
    t, theta = _series(t, theta, "theta", 3)
    figure, (ax,) = _new_figure()
    ax.set_title("Fig. 3  Actuated joint angles θᵢ")
    _plot_motors(ax, t, theta, "θ")
    ax.set_ylabel("joint angle θᵢ [rad]")
    _finish(ax, t)
    return figure


def omega_figure(t: Any, omega: Any) -> Figure:
    """Build Fig. 4: the actuated joint rates omega_1..3 against time.

    Args:
        t: sample times (N,) [s].
        omega: actuated joint rates (N, 3) [rad/s].

    Returns:
        The figure.

    Raises:
        ParameterError: on a bad time grid or a wrong shape or non-finite value.
    """
    t, omega = _series(t, omega, "omega", 3)
    figure, (ax,) = _new_figure()
    ax.set_title("Fig. 4  Actuated joint rates ωᵢ")
    _plot_motors(ax, t, omega, "ω")
    ax.set_ylabel("joint rate ωᵢ [rad/s]")
    _finish(ax, t)
    return figure


def torque_figure(t: Any, tau: Any) -> Figure:
    """Build Fig. 5: the driving torques tau_1..3 against time.

    Args:
        t: sample times (N,) [s].
        tau: driving torques (N, 3) [N m].

    Returns:
        The figure.

    Raises:
        ParameterError: on a bad time grid or a wrong shape or non-finite value.
    """
    t, tau = _series(t, tau, "tau", 3)
    figure, (ax,) = _new_figure()
    ax.set_title("Fig. 5  Driving torques τᵢ")
    _plot_motors(ax, t, tau, "τ")
    ax.axhline(0.0, color="0.3", lw=0.8)
    ax.set_ylabel("driving torque τᵢ [N m]")
    _finish(ax, t)
    return figure


def inertia_figure(t: Any, J_hat_entries: Any) -> Figure:
    """Build Fig. 6: the six entries of the generalized inertia J-hat (Eq. 25) against time.

    The entries are drawn signed, as computed: the diagonal J-hat_11, _22,
    _33 in the top panel, the coupling terms J-hat_12, _13, _23 in the bottom
    one, since they are an order of magnitude smaller and may be negative.

    Args:
        t: sample times (N,) [s].
        J_hat_entries: J-hat entries (N, 6) [kg m^2], columns J11, J22, J33,
            J12, J13, J23.

    Returns:
        The figure.

    Raises:
        ParameterError: on a bad time grid or a wrong shape or non-finite value.
    """
    t, J = _series(t, J_hat_entries, "J_hat_entries", len(J_HAT_NAMES))
    figure, (top, bottom) = _new_figure(2)
    figure.suptitle("Fig. 6  Generalized inertia Ĵᵢⱼ in θ coordinates (signed)")
    for panel, columns, label in ((top, (0, 1, 2), "diagonal"), (bottom, (3, 4, 5), "coupling")):
        for style, colour, k in zip(_MOTOR_STYLES, _MOTOR_COLOURS, columns):
            name = J_HAT_NAMES[k]
            panel.plot(t, J[:, k], style, color=colour, lw=1.6, label=_sub("Ĵ", name[1:]))
        panel.set_ylabel(f"{label}\nĴᵢⱼ [kg m²]")
        _finish(panel, t)
    bottom.axhline(0.0, color="0.3", lw=0.8)
    return figure


def save_figure(figure: Figure, path: str | os.PathLike[str], *, dpi: float = DPI) -> Path:
    """Save a figure to a PNG file atomically.

    Args:
        figure: the figure to render.
        path: the PNG file to write. Its folder must exist.
        dpi: resolution [dots per inch].

    Returns:
        ``path`` as a :class:`~pathlib.Path`.

    Raises:
        OutputError: when the file cannot be written; no partial file is left.
    """
    path = Path(path)
    with atomic_open(path, "wb") as handle:
        # No "Software" stamp: it carries the matplotlib version, which would
        # make otherwise identical runs give different bytes.
        # zlib level 1: encoding at the default level took a third of the render
        # time, for files only about 15 % smaller.
        figure.savefig(handle, format="png", dpi=dpi, metadata={"Software": None}, pil_kwargs={"compress_level": 1})
    logger.info("wrote figure %s", path)
    return path


def plot_platform_pose(path: str | os.PathLike[str], t: Any, pose: Any) -> Path:
    """Write Fig. 2, the platform pose (see :func:`pose_figure`), to a PNG. Returns the path."""
    return save_figure(pose_figure(t, pose), path)


def plot_theta(path: str | os.PathLike[str], t: Any, theta: Any) -> Path:
    """Write Fig. 3, theta_i(t) [rad] (see :func:`theta_figure`), to a PNG. Returns the path."""
    return save_figure(theta_figure(t, theta), path)


def plot_omega(path: str | os.PathLike[str], t: Any, omega: Any) -> Path:
    """Write Fig. 4, omega_i(t) [rad/s] (see :func:`omega_figure`), to a PNG. Returns the path."""
    return save_figure(omega_figure(t, omega), path)


def plot_torque(path: str | os.PathLike[str], t: Any, tau: Any) -> Path:
    """Write Fig. 5, tau_i(t) [N m] (see :func:`torque_figure`), to a PNG. Returns the path."""
    return save_figure(torque_figure(t, tau), path)


def plot_inertia(path: str | os.PathLike[str], t: Any, J_hat_entries: Any) -> Path:
    """Write Fig. 6, the J-hat_ij(t) [kg m^2] (see :func:`inertia_figure`), to a PNG. Returns the path."""
    return save_figure(inertia_figure(t, J_hat_entries), path)


def _checked_series(t: Any, pose: Any, theta: Any, omega: Any, tau: Any, J_hat_entries: Any) -> tuple[np.ndarray, ...]:
    """Check the six series of :func:`write_all_figures`; return them as float arrays, t first."""
    t = as_time(t)
    checked: Sequence[tuple[str, Any, int]] = (
        ("pose", pose, 3),
        ("theta", theta, 3),
        ("omega", omega, 3),
        ("tau", tau, 3),
        ("J_hat_entries", J_hat_entries, len(J_HAT_NAMES)),
    )
    return (t, *(as_samples(x, name, t.size, k) for name, x, k in checked))


def _can_fork() -> bool:
    """Whether rendering in a second process can help: POSIX fork and more than one core to run on."""
    if not hasattr(os, "fork"):
        return False
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1
    return cores > 1


def write_all_figures(
    out_dir: str | os.PathLike[str],
    t: Any,
    pose: Any,
    theta: Any,
    omega: Any,
    tau: Any,
    J_hat_entries: Any,
    *,
    parallel: bool = False,
) -> list[Path]:
    """Write Fig. 2 to 6 into a folder under the names of :data:`FIGURE_FILES`.

    All inputs are checked before any file is written, so bad data leaves
    the folder as it was. With ``parallel`` (on a POSIX system with more than
    one core), the figures of :data:`_CHILD_FIGURES` are rendered in a forked
    child process at the same time as the others.

    Args:
        out_dir: the folder; created with its parents if missing.
        t: sample times (N,) [s].
        pose: platform pose (N, 3): x_p [m], z_p [m], gamma [rad].
        theta: actuated joint angles (N, 3) [rad].
        omega: actuated joint rates (N, 3) [rad/s].
        tau: driving torques (N, 3) [N m].
        J_hat_entries: J-hat entries (N, 6) [kg m^2], columns J11, J22, J33,
            J12, J13, J23.
        parallel: render in two processes.

    Returns:
        The five PNG paths, Fig. 2 first.

    Raises:
        ParameterError: on a bad time grid or a wrong shape or non-finite value.
        OutputError: when the folder or a file cannot be written.
    """
    t, pose, theta, omega, tau, J_hat_entries = _checked_series(t, pose, theta, omega, tau, J_hat_entries)
    folder = ensure_directory(out_dir)
    jobs = {
        "pose": (plot_platform_pose, pose),
        "theta": (plot_theta, theta),
        "omega": (plot_omega, omega),
        "torque": (plot_torque, tau),
        "inertia": (plot_inertia, J_hat_entries),
    }
    if parallel and _can_fork():
        _write_in_two_processes(folder, jobs, t)
    else:
        for key, (writer, x) in jobs.items():
            writer(folder / FIGURE_FILES[key], t, x)
    return [folder / FIGURE_FILES[key] for key in jobs]


class _Stopped(BaseException):
    """A rendering process was told to stop (SIGTERM): unwind, so that its temporary file and child go."""


def _raise_stopped(signum, frame) -> None:
    import signal

    # Once: a second SIGTERM (the whole group's, then the caller's own) must not cut the cleanup short,
    # which waits for this process's own child.
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    raise _Stopped(signum)


def _stop_on_sigterm_only() -> None:
    """Signal handling of a forked rendering process: SIGTERM unwinds it; SIGINT and SIGHUP are ignored.

    A Ctrl-C or a hang-up reaches the whole process group: the process that
    forked this one decides what it means, and stops it with SIGTERM (the
    handlers inherited from it would unwind into its code, not this copy's).
    """
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGHUP, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, _raise_stopped)


_CHILD_FIGURES = ("pose", "inertia")
"""Figures the forked child of :func:`_write_in_two_processes` renders: the two with two panels,
which take about as long to draw as the three others together."""


def _write_in_two_processes(folder: Path, jobs: dict[str, tuple], t: np.ndarray) -> None:
    """Render the figures of :data:`_CHILD_FIGURES` in a forked child while this process renders the others.

    matplotlib renders in one thread, and the five figures were half of a
    --no-viz run. The child inherits the imported matplotlib and the arrays
    (copy on write), writes its PNGs atomically like the parent, sends a
    failure's message through a pipe, and ends with ``os._exit``, so that
    none of the parent's cleanups runs twice. If the parent fails or is
    interrupted, it stops the child (SIGTERM, which unwinds it and removes
    its temporary file) and reaps it before re-raising.
    """
    import signal

    from matplotlib.backends import backend_agg  # noqa: F401  loaded once, before the fork

    mine = [key for key in jobs if key not in _CHILD_FIGURES]
    read, write = os.pipe()
    pid = os.fork()
    if pid == 0:  # the child
        code = 1
        try:
            os.close(read)
            _stop_on_sigterm_only()
            for key in _CHILD_FIGURES:
                writer, x = jobs[key]
                writer(folder / FIGURE_FILES[key], t, x)
            code = 0
        except BaseException as error:  # noqa: BLE001  reported to the parent, which raises it
            os.write(write, f"{error}".encode("utf-8", "replace")[:4000])
        finally:
            os._exit(code)
    os.close(write)
    done = False
    try:
        for key in mine:
            writer, x = jobs[key]
            writer(folder / FIGURE_FILES[key], t, x)
        with os.fdopen(read, "rb") as pipe:
            message = pipe.read().decode("utf-8", "replace")
        _, status = os.waitpid(pid, 0)
        done = True
    finally:
        if not done:
            with contextlib.suppress(OSError):
                os.close(read)  # unless fdopen took it over, which closes it itself
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGTERM)  # it unwinds, removing its temporary file
            os.waitpid(pid, 0)
    if os.waitstatus_to_exitcode(status) != 0:
        raise OutputError(message or f"the figure process failed with status {status}", path=folder)


class FigureProcess:
    """A process forked at once that imports matplotlib, then writes the five figures when given the data.

    Importing matplotlib and drawing the figures take most of a run, while
    the computation needs Pinocchio but not matplotlib. Forked before either
    is imported, this process loads matplotlib while the caller loads
    Pinocchio and computes; :meth:`writing` then sends it the series through
    a pipe, and it writes the figures with :func:`write_all_figures` in two
    processes (itself and a child of its own, sharing its matplotlib).

    Where fork is unavailable or only one core is free, nothing is forked and
    :meth:`writing` writes the figures in the calling process instead.

    Use it as a context manager: leaving stops the process (SIGTERM, then
    reaps it; it kills and reaps its own child first), so that an error or a
    signal in the caller leaves no process behind. Fork it before opening any
    file or thread the figures do not need, since the process inherits them.

    Example:
        >>> with FigureProcess() as figures:          # doctest: +SKIP
        ...     result = compute()                      # meanwhile, matplotlib loads
        ...     with figures.writing(folder, t, pose, theta, omega, tau, J):
        ...         other_work()                        # meanwhile, the figures render
    """

    def __init__(self) -> None:
        self._pid: int | None = None
        self._data: int | None = None  # write end of the data pipe
        self._status: int | None = None  # read end of the status pipe
        if _can_fork():
            self._fork()

    def _fork(self) -> None:
        import signal

        data_read, data_write = os.pipe()
        status_read, status_write = os.pipe()
        pid = os.fork()
        if pid == 0:  # the figure process; it never returns into the caller's code
            code = 1
            try:
                os.close(data_write)
                os.close(status_read)
                _stop_on_sigterm_only()
                code = _serve_figures(data_read, status_write)
            except BaseException:  # noqa: BLE001  stopped by the caller, or the caller is gone
                pass
            finally:
                os._exit(code)
        os.close(data_read)
        os.close(status_write)
        self._pid, self._data, self._status = pid, data_write, status_read

    def __enter__(self) -> FigureProcess:
        return self

    def __exit__(self, kind, error, traceback) -> None:
        self.close()

    @contextlib.contextmanager
    def writing(self, out_dir: str | os.PathLike[str], *series: Any) -> Iterator[list[Path]]:
        """Write Fig. 2 to 6 into ``out_dir`` while the ``with`` block runs.

        The series are checked, and the folder made, here. Leaving the block
        normally waits for the figures; leaving it by an exception stops the
        figure process first, so that nothing writes into ``out_dir`` any more.
        Without a figure process, the figures are written before the block runs.

        Args:
            out_dir: the folder; created with its parents if missing.
            *series: the six series of :func:`write_all_figures`: t (N,) [s],
                pose, theta, omega, tau (N, 3) and J_hat_entries (N, 6).

        Yields:
            The five PNG paths, Fig. 2 first.

        Raises:
            ParameterError: on a bad time grid or a wrong shape or non-finite value.
            OutputError: when the folder or a file cannot be written.
        """
        series = _checked_series(*series)
        folder = ensure_directory(out_dir)
        paths = [folder / name for name in FIGURE_FILES.values()]
        if self._pid is None:
            write_all_figures(folder, *series)
            yield paths
            return
        try:
            self._send(folder, series)
            yield paths
            self._wait(folder)
        except BaseException:
            self.close()
            raise

    def _send(self, folder: Path, series: tuple[np.ndarray, ...]) -> None:
        import pickle

        data, self._data = self._data, None
        try:
            with os.fdopen(data, "wb") as pipe:
                pickle.dump((folder, series), pipe, protocol=pickle.HIGHEST_PROTOCOL)
        except BrokenPipeError:
            pass  # the process has ended already; _wait reports why

    def _wait(self, folder: Path) -> None:
        import pickle

        status, self._status = self._status, None
        with os.fdopen(status, "rb") as pipe:
            report = pipe.read()
        pid, self._pid = self._pid, None
        _, code = os.waitpid(pid, 0)
        if os.waitstatus_to_exitcode(code) != 0 or report:
            message, path = pickle.loads(report) if report else (f"the figure process failed with status {code}", None)
            raise OutputError(message, path=path or folder)

    def close(self) -> None:
        """Stop the figure process, if it still runs, and reap it. Safe to call more than once."""
        import signal

        for fd in (self._data, self._status):
            if fd is not None:
                with contextlib.suppress(OSError):
                    os.close(fd)
        self._data = self._status = None
        pid, self._pid = self._pid, None
        if pid is not None:
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGTERM)
            os.waitpid(pid, 0)


def _serve_figures(data: int, status: int) -> int:
    """The figure process's work: import matplotlib, wait for the series, write the figures; return the exit code.

    A failure is reported as a pickled (message, path) on the status pipe.
    If the caller closes the data pipe without sending anything (it failed
    before the figures), this returns quietly.
    """
    import pickle

    try:
        from matplotlib.backends import backend_agg  # noqa: F401  the long part, while the caller computes
        from matplotlib import figure  # noqa: F401

        with os.fdopen(data, "rb") as pipe:
            try:
                folder, series = pickle.load(pipe)
            except EOFError:
                return 0
        write_all_figures(folder, *series, parallel=True)
        return 0
    except Exception as error:  # noqa: BLE001  reported to the caller, which raises it
        report = (str(error), getattr(error, "path", None))
        with contextlib.suppress(OSError), os.fdopen(status, "wb") as pipe:
            pipe.write(pickle.dumps(report))
        return 1
