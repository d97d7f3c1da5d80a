"""Tests of rrc_rrs_pin.cli.plots: valid PNGs of the right size, readable labels, atomic writes."""

from __future__ import annotations

import os
import struct
import subprocess
import sys
import time
import zlib
from pathlib import Path

import numpy as np
import pytest

from rrc_rrs_pin.cli import plots
from rrc_rrs_pin.errors import ParameterError
from rrc_rrs_pin.outputs import OutputError

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
EXPECTED_PIXELS = (1200, 675)
"""8 x 4.5 in at 150 dpi [px]: the brief's size, checked as literal numbers, not re-derived."""

T1 = 20.0
"""Duration of the paper's screening trajectory, Eq. 30 [s]."""


def cycloid_motion(n: int = 201):
    """The paper's cycloid pose (Eq. 30) with made-up smooth theta, omega, tau and J-hat."""
    t = np.linspace(0.0, T1, n)
    s = t / T1 - np.sin(2.0 * np.pi * t / T1) / (2.0 * np.pi)
    pose = np.column_stack([-0.1 * s + 0.05, 0.12 * s + 0.18, np.pi * (s - 0.5) / 9.0])
    theta = np.column_stack([0.4 + 0.6 * s, 0.9 + 0.3 * s, 1.1 + 0.5 * s])
    omega = np.gradient(theta, t, axis=0)
    tau = np.column_stack([-12.0 + 5.0 * s, 18.0 - 3.0 * s, 20.0 - 8.0 * s])
    J_hat = np.column_stack(
        [0.12 + 0.03 * s, 0.25 - 0.05 * s, 0.22 + 0.04 * s, -0.03 - 0.01 * s, -0.02 - 0.005 * s, 0.01 - 0.02 * s]
    )
    return t, pose, theta, omega, tau, J_hat


def png_size(path: Path) -> tuple[int, int]:
    """Check a PNG's signature and IHDR chunk (with its CRC) and return (width, height) [px]."""
    data = path.read_bytes()
    assert data[:8] == PNG_SIGNATURE, f"{path.name} is not a PNG"
    length, kind = struct.unpack(">I4s", data[8:16])
    assert kind == b"IHDR" and length == 13
    body = data[16 : 16 + length]
    (crc,) = struct.unpack(">I", data[16 + length : 20 + length])
    assert crc == zlib.crc32(kind + body), "corrupt IHDR chunk"
    assert data.endswith(b"IEND\xaeB`\x82"), f"{path.name} is truncated"
    width, height = struct.unpack(">II", body[:8])
    return width, height


def test_write_all_figures_writes_five_valid_pngs_under_fixed_names(tmp_path):
    """All five figures are written, in order, as complete PNGs of 1200 x 675 px, and nothing else."""
    out = tmp_path / "new" / "figures"  # missing folders are created
    paths = plots.write_all_figures(out, *cycloid_motion())
    names = ["fig2_platform_pose.png", "fig3_theta.png", "fig4_omega.png", "fig5_torque.png", "fig6_inertia.png"]
    assert [p.name for p in paths] == names
    assert sorted(p.name for p in out.iterdir()) == sorted(names), "no temporary file may be left"
    for path in paths:
        assert png_size(path) == EXPECTED_PIXELS


def test_pngs_decode_and_are_not_blank(tmp_path):
    """Each PNG decodes to a 675 x 1200 image with drawn content (many distinct colours)."""
    from matplotlib.image import imread

    for path in plots.write_all_figures(tmp_path, *cycloid_motion()):
        image = imread(path)
        assert image.shape[:2] == EXPECTED_PIXELS[::-1]
        rgba = np.ascontiguousarray(np.round(image * 255.0).astype(np.uint8))
        colours = np.unique(rgba.view(np.uint32))  # one 32-bit value per RGBA pixel
        assert len(colours) > 20, f"{path.name} looks blank"


@pytest.mark.parametrize(
    ("builder", "columns", "figure_number", "units"),
    [
        (plots.theta_figure, 2, "Fig. 3", "[rad]"),
        (plots.omega_figure, 3, "Fig. 4", "[rad/s]"),
        (plots.torque_figure, 4, "Fig. 5", "[N m]"),
    ],
)
def test_motor_figures_are_labelled(builder, columns, figure_number, units):
    """Fig. 3-5 name their paper figure, label time [s] and the quantity with its unit, and list 3 motors."""
    motion = cycloid_motion()
    figure = builder(motion[0], motion[columns])
    (ax,) = figure.axes
    assert ax.get_title().startswith(figure_number)
    assert ax.get_xlabel() == "time t [s]"
    assert units in ax.get_ylabel()
    assert len(ax.get_legend().get_texts()) == 3
    assert ax.get_xgridlines() and all(line.get_visible() for line in ax.get_xgridlines()), "grid is off"


def test_pose_figure_shows_millimetres_and_radians():
    """Fig. 2 plots x_p and z_p in mm (values x1000) and gamma in rad."""
    t, pose, *_ = cycloid_motion()
    figure = plots.pose_figure(t, pose)
    assert figure.get_suptitle().startswith("Fig. 2")
    top, bottom = figure.axes[:2]
    assert "[mm]" in top.get_ylabel() and "[rad]" in bottom.get_ylabel()
    x_line, z_line = top.get_lines()[:2]
    np.testing.assert_array_equal(x_line.get_ydata(), 1e3 * pose[:, 0])
    np.testing.assert_array_equal(z_line.get_ydata(), 1e3 * pose[:, 1])
    np.testing.assert_array_equal(bottom.get_lines()[0].get_ydata(), pose[:, 2])


def test_inertia_figure_draws_signed_entries_in_two_panels():
    """Fig. 6 draws J11, J22, J33 on top and the signed J12, J13, J23 below, in kg m^2."""
    t, *_, J_hat = cycloid_motion()
    figure = plots.inertia_figure(t, J_hat)
    assert figure.get_suptitle().startswith("Fig. 6")
    top, bottom = figure.axes
    for panel, columns in ((top, (0, 1, 2)), (bottom, (3, 4, 5))):
        assert "kg m²" in panel.get_ylabel()
        lines = panel.get_lines()
        for line, k in zip(lines, columns):
            np.testing.assert_array_equal(line.get_ydata(), J_hat[:, k])
        labels = [text.get_text() for text in panel.get_legend().get_texts()]
        subscripts = {"11": "₁₁", "22": "₂₂", "33": "₃₃", "12": "₁₂", "13": "₁₃", "23": "₂₃"}
        assert labels == ["Ĵ" + subscripts[plots.J_HAT_NAMES[k][1:]] for k in columns]
    assert np.all(bottom.get_lines()[0].get_ydata() < 0.0), "J12 must be drawn with its sign"


def test_each_figure_writer_returns_its_path(tmp_path):
    """The per-figure writers write a valid PNG at the given path and return it."""
    t, pose, theta, omega, tau, J_hat = cycloid_motion()
    written = [
        plots.plot_platform_pose(tmp_path / "a.png", t, pose),
        plots.plot_theta(tmp_path / "b.png", t, theta),
        plots.plot_omega(tmp_path / "c.png", t, omega),
        plots.plot_torque(tmp_path / "d.png", t, tau),
        plots.plot_inertia(tmp_path / "e.png", t, J_hat),
    ]
    assert written == [tmp_path / n for n in ("a.png", "b.png", "c.png", "d.png", "e.png")]
    assert all(png_size(p) == EXPECTED_PIXELS for p in written)


def test_bad_data_writes_nothing(tmp_path):
    """A wrong shape raises ParameterError before anything is written: the folder is not even created."""
    t, pose, theta, omega, tau, J_hat = cycloid_motion()
    out = tmp_path / "figures"
    with pytest.raises(ParameterError, match=r"J_hat_entries must have shape \(201, 6\)"):
        plots.write_all_figures(out, t, pose, theta, omega, tau, J_hat[:, :3])
    assert not out.exists()


def test_unwritable_folder_raises_output_error(tmp_path):
    """A folder under a regular file cannot be created: OutputError names the path (tests run as root)."""
    (tmp_path / "afile").write_text("")
    t, _, theta, *_ = motion = cycloid_motion()
    with pytest.raises(OutputError, match="afile"):
        plots.write_all_figures(tmp_path / "afile" / "figs", *motion)
    with pytest.raises(OutputError, match="afile"):
        plots.plot_theta(tmp_path / "afile" / "fig3.png", t, theta)
    assert [p.name for p in tmp_path.iterdir()] == ["afile"]


def test_failed_render_keeps_the_old_png(tmp_path):
    """When rendering fails midway, the previous PNG stays intact and no temporary file is left."""
    t, *_, tau, _ = cycloid_motion()
    path = plots.plot_torque(tmp_path / "fig5_torque.png", t, tau)
    before = path.read_bytes()

    class BrokenFigure:
        def savefig(self, handle, **kwargs):
            handle.write(PNG_SIGNATURE + b"half an image")
            raise RuntimeError("renderer crashed")

    with pytest.raises(RuntimeError, match="renderer crashed"):
        plots.save_figure(BrokenFigure(), path)  # type: ignore[arg-type]
    assert path.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["fig5_torque.png"]


def test_plotting_leaves_matplotlib_global_state_alone(tmp_path):
    """Writing figures neither imports pyplot nor changes any rcParams, backend included."""
    # Reading rcParams["backend"] through the mapping would itself resolve the
    # backend and import pyplot, so the raw entry is read with dict.__getitem__.
    script = (
        "import sys, matplotlib, numpy as np\n"
        "def snapshot():\n"
        "    rc = matplotlib.rcParams\n"
        "    values = {k: rc[k] for k in rc if k != 'backend'}\n"
        "    values['backend'] = dict.__getitem__(rc, 'backend')\n"
        "    return values\n"
        "before = snapshot()\n"
        "from rrc_rrs_pin.cli import plots\n"
        "t = np.linspace(0.0, 1.0, 5)\n"
        f"plots.plot_theta({str(tmp_path / 'x.png')!r}, t, np.ones((5, 3)))\n"
        "assert 'matplotlib.pyplot' not in sys.modules, 'pyplot was imported'\n"
        "after = snapshot()\n"
        "changed = [k for k in set(before) | set(after) if before.get(k) != after.get(k)]\n"
        "assert not changed, changed\n"
    )
    root = Path(__file__).resolve().parents[1]
    result = subprocess.run(
        [sys.executable, "-W", "error", "-c", script], cwd=root, capture_output=True, text=True, check=False
    )
    assert result.returncode == 0, result.stderr


def test_figures_rendered_in_two_processes_are_the_same_files(tmp_path):
    """parallel=True writes the very bytes of the sequential run, and nothing else."""
    sequential = plots.write_all_figures(tmp_path / "one", *cycloid_motion())
    parallel = plots.write_all_figures(tmp_path / "two", *cycloid_motion(), parallel=True)
    assert [p.name for p in parallel] == [p.name for p in sequential]
    for a, b in zip(sequential, parallel):
        assert a.read_bytes() == b.read_bytes(), a.name
    assert sorted(p.name for p in (tmp_path / "two").iterdir()) == sorted(p.name for p in sequential)


def test_a_failure_in_the_figure_process_is_an_output_error(tmp_path):
    """When the child cannot write Fig. 6 (a folder in its place), the parent raises its message."""
    (tmp_path / "fig6_inertia.png").mkdir()
    with pytest.raises(OutputError, match="fig6_inertia.png"):
        plots.write_all_figures(tmp_path, *cycloid_motion(), parallel=True)
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")], "no temporary file may be left"


# --------------------------------------------------------------------------- the figure process


def test_the_figure_process_writes_the_very_bytes_of_the_sequential_run(tmp_path):
    """FigureProcess (forked before matplotlib is needed, fed through a pipe) writes the same five files."""
    sequential = plots.write_all_figures(tmp_path / "one", *cycloid_motion())
    with plots.FigureProcess() as figures:
        with figures.writing(tmp_path / "two", *cycloid_motion()) as paths:
            pass
    assert [p.name for p in paths] == [p.name for p in sequential]
    for a, b in zip(sequential, paths):
        assert a.read_bytes() == b.read_bytes(), a.name
    assert sorted(p.name for p in (tmp_path / "two").iterdir()) == sorted(p.name for p in sequential)


def test_without_fork_the_figures_are_written_in_this_process(tmp_path, monkeypatch):
    """Where os.fork is missing, nothing is forked and writing() writes the same files before its block runs."""
    sequential = plots.write_all_figures(tmp_path / "one", *cycloid_motion())
    monkeypatch.delattr(plots.os, "fork")
    with plots.FigureProcess() as figures:
        assert figures._pid is None
        with figures.writing(tmp_path / "two", *cycloid_motion()) as paths:
            assert all(p.is_file() for p in paths)
    for a, b in zip(sequential, paths):
        assert a.read_bytes() == b.read_bytes(), a.name


@pytest.mark.parametrize("blocked", ["fig3_theta.png", "fig6_inertia.png"], ids=["its own figure", "its child's"])
def test_a_failure_in_the_figure_process_is_an_output_error_naming_the_file(tmp_path, blocked):
    """A folder in place of a figure, whichever of the two rendering processes writes it: OutputError, no temporary."""
    (tmp_path / blocked).mkdir()
    with plots.FigureProcess() as figures:
        with pytest.raises(OutputError, match=blocked):
            with figures.writing(tmp_path, *cycloid_motion()):
                pass
        assert figures._pid is None, "the failed process must have been reaped"
    assert not [p.name for p in tmp_path.iterdir() if p.name.startswith(".")], "no temporary file may be left"


def test_bad_series_are_refused_before_anything_is_sent(tmp_path):
    """A NaN in tau: ParameterError in the caller, no file, and leaving stops the waiting process."""
    t, pose, theta, omega, tau, J_hat = cycloid_motion()
    tau[3, 1] = np.nan
    with plots.FigureProcess() as figures:
        with pytest.raises(ParameterError, match="tau"):
            with figures.writing(tmp_path / "figs", t, pose, theta, omega, tau, J_hat):
                pass
    assert figures._pid is None
    assert not (tmp_path / "figs").exists() or not list((tmp_path / "figs").iterdir())


def _gone(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    return False


def test_an_exception_while_the_figures_render_stops_both_processes(tmp_path, monkeypatch):
    """The caller fails while the figure process and its child are each inside a figure: both are gone after."""
    started = tmp_path / "started"

    def stuck(path, t, x):
        with open(started, "a", encoding="utf-8") as handle:
            handle.write(f"{os.getpid()}\n")
        time.sleep(120)

    monkeypatch.setattr(plots, "plot_theta", stuck)  # the figure process's own first figure
    monkeypatch.setattr(plots, "plot_platform_pose", stuck)  # its child's first figure
    with pytest.raises(RuntimeError, match="caller failed"):
        with plots.FigureProcess() as figures:
            with figures.writing(tmp_path / "figs", *cycloid_motion()):
                deadline = time.monotonic() + 60.0
                while not (started.exists() and len(started.read_text().split()) == 2):
                    assert time.monotonic() < deadline, "the two rendering processes did not start"
                    time.sleep(0.02)
                raise RuntimeError("caller failed")
    pids = [int(p) for p in started.read_text().split()]
    assert len(set(pids)) == 2 and os.getpid() not in pids
    assert all(_gone(pid) for pid in pids), pids
