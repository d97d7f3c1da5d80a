"""The study's PNGs: workspace maps, the sweep's Pareto plot, the optimum against the base design.

Figures are built on a bare matplotlib Figure with its own Agg canvas, never
through pyplot, and rendered to bytes, so a command can render them all
before it writes any file.
"""

from __future__ import annotations

import io
import math
from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.colors import ListedColormap
from matplotlib.figure import Figure
from matplotlib.patches import Patch

from ._workspace import CLASSES, DIRECT_SINGULAR, INVERSE_SINGULAR, WorkspaceResult

DPI = 120
_UNREACHABLE_COLOURS = ("#f2d7d5", "#d9b3ae", "#d6e4f0", "#a9c4de", "#dcedc8", "#b5d39a")
"""Pastel pairs per leg (stretched lighter, folded darker)."""
_SINGULAR_COLOURS = {INVERSE_SINGULAR: "#ff8c00", DIRECT_SINGULAR: "#d62728"}


def png_bytes(figure: Figure) -> bytes:
    """Render a figure to PNG bytes (no Software stamp, so equal figures give equal bytes)."""
    FigureCanvasAgg(figure)
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png", dpi=DPI, metadata={"Software": None})
    return buffer.getvalue()


def map_figure(result: WorkspaceResult, slice_index: int) -> Figure:
    """One x_p-z_p slice at gamma = spec.slices[k]: a panel per working mode, the trajectory drawn on each.

    Colour: the conditioning index where regular; pastel per leg where out of
    reach (lighter: stretched, darker: folded); orange and red within the
    singular tolerance of an inverse or a direct singularity. The black dashed
    line is det Jx = 0, the direct-singularity locus.
    """
    spec = result.spec
    x, z, _ = spec.axes()
    gamma = spec.slices[slice_index]
    modes = list(result.slices)
    cols = min(4, len(modes))
    rows = math.ceil(len(modes) / cols)
    figure = Figure(figsize=(3.3 * cols + 1.2, 3.4 * rows + 0.9), layout="constrained")
    axes = np.atleast_1d(figure.subplots(rows, cols, sharex=True, sharey=True, squeeze=False)).ravel()
    extent = (x[0], x[-1], z[0], z[-1])
    image = None
    classes = ListedColormap([(1, 1, 1, 0), *_UNREACHABLE_COLOURS, _SINGULAR_COLOURS[INVERSE_SINGULAR], _SINGULAR_COLOURS[DIRECT_SINGULAR]])
    near = np.abs(result.trajectory[:, 2] - gamma) <= 0.5 * np.max(np.abs(np.diff(result.trajectory[:, 2])), initial=0.0) + 1e-12
    for ax, name in zip(axes, modes):
        m = result.slices[name][slice_index]
        shape = (len(x), len(z))
        klass = m.klass.reshape(shape).T
        cond = np.where(m.regular, m.conditioning, np.nan).reshape(shape).T
        image = ax.imshow(cond, origin="lower", extent=extent, aspect="auto", cmap="viridis", vmin=0.0, vmax=1.0)
        ax.imshow(np.where(klass == 0, np.nan, klass), origin="lower", extent=extent, aspect="auto", cmap=classes,
                  vmin=-0.5, vmax=len(CLASSES) - 0.5, interpolation="nearest")  # fmt: skip
        det = m.direct_det.reshape(shape).T
        if np.nanmin(det, initial=np.inf) < 0 < np.nanmax(det, initial=-np.inf):
            ax.contour(x, z, np.nan_to_num(det, nan=np.nan), levels=[0.0], colors="k", linestyles="--", linewidths=1.0)
        ax.plot(result.trajectory[:, 0], result.trajectory[:, 1], color="w", lw=3.0)
        ax.plot(result.trajectory[:, 0], result.trajectory[:, 1], color="#e6007e", lw=1.5)
        if np.any(near):
            ax.plot(result.trajectory[near, 0], result.trajectory[near, 1], "o", color="#e6007e", mec="w", ms=6)
        ax.set_title(f"mode {name}: {100 * np.mean(m.regular):.0f} % regular", fontsize=10)
        ax.set_aspect("equal")
    for ax in axes[len(modes):]:
        ax.set_visible(False)
    for ax in axes[(rows - 1) * cols:]:
        ax.set_xlabel(r"$x_p$ [m]")
    for ax in axes[::cols]:
        ax.set_ylabel(r"$z_p$ [m]")
    figure.colorbar(image, ax=list(axes[: len(modes)]), label="conditioning index 1/cond(J) [-]", shrink=0.8)
    handles = [Patch(color=c, label=CLASSES[k + 1]) for k, c in enumerate(_UNREACHABLE_COLOURS)]
    handles += [Patch(color=_SINGULAR_COLOURS[INVERSE_SINGULAR], label="inverse-singular band"),
                Patch(color=_SINGULAR_COLOURS[DIRECT_SINGULAR], label="direct-singular band")]  # fmt: skip
    figure.legend(handles=handles, loc="outside lower center", ncols=4, fontsize=8, frameon=False)
    figure.suptitle(
        rf"Workspace at $\gamma$ = {math.degrees(gamma):.1f}°: trajectory (Eq. 30) in magenta, dot where its $\gamma$ is this slice's; "
        rf"dashed: det $J_x$ = 0; band: margin < {spec.singular_tolerance:g}", fontsize=10,
    )  # fmt: skip
    return figure


def pareto_figure(records: list[dict[str, Any]], front: list[int], min_margin: float, base: dict[str, Any] | None = None) -> Figure:
    """Peak |tau| (log scale) against workspace volume for every finished design, coloured by margin.

    The Pareto front joins the designs whose trajectory keeps a margin >=
    ``min_margin``; the others are drawn as hollow grey circles (their torques
    grow without bound as the margin goes to 0).
    """
    figure = Figure(figsize=(7.5, 5.0), layout="constrained")
    ax = figure.subplots()
    ok = [r for r in records if r["status"] == "ok" and r["margin"] >= min_margin]
    near = [r for r in records if r["status"] == "ok" and r["margin"] < min_margin]
    if near:
        ax.scatter([r["workspace_volume"] for r in near], [r["peak_tau"] for r in near], s=28, facecolors="none",
                   edgecolors="0.5", linewidths=0.8, label=f"margin < {min_margin:g} along the trajectory")  # fmt: skip
    if ok:
        points = ax.scatter([r["workspace_volume"] for r in ok], [r["peak_tau"] for r in ok], c=[r["margin"] for r in ok],
                            cmap="viridis", s=28, edgecolors="k", linewidths=0.3)  # fmt: skip
        figure.colorbar(points, ax=ax, label="singularity margin along the trajectory [-]")
    ax.set_yscale("log")
    by_id = {r["id"]: r for r in ok}
    f = [by_id[k] for k in front]
    ax.plot([r["workspace_volume"] for r in f], [r["peak_tau"] for r in f], "-", color="#e6007e", lw=1.5, label="Pareto front")
    if base is not None and base.get("status") == "ok":
        ax.plot(base["workspace_volume"], base["peak_tau"], "*", color="#e6007e", ms=14, mec="k", label="base (paper) design")
    failed = sum(r["status"] != "ok" for r in records)
    ax.set_xlabel(r"workspace volume (regular poses of the grid) [m$^2$ rad]")
    ax.set_ylabel(r"peak $|\tau|$ over the motors [N m]")
    ax.set_title(f"{len(records)} designs, {failed} out of reach or failed (not shown)", fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=9)
    return figure


def comparison_figure(report: dict[str, Any]) -> Figure:
    """The optimum's figures beside the base design's, as ratios best / base."""
    metrics = ["peak_tau1", "peak_tau2", "peak_tau3", "rms_tau2", "energy", "peak_power", "margin", "min_conditioning", "workspace_volume"]
    best, base = report["best"]["metrics"], report["base"]["metrics"]
    shown = [m for m in metrics if base.get(m) not in (None, 0.0) and best.get(m) is not None]
    figure = Figure(figsize=(8.0, 4.2), layout="constrained")
    ax = figure.subplots()
    ratios = [best[m] / base[m] for m in shown]
    higher_is_better = {"margin", "min_conditioning", "workspace_volume"}
    better = [(r >= 1) if m in higher_is_better else (r <= 1) for m, r in zip(shown, ratios)]
    bars = ax.bar(range(len(shown)), ratios, color=["#1f77b4" if b else "#d62728" for b in better])
    for bar, m in zip(bars, shown):
        ax.annotate(f"{best[m]:.3g}\n({base[m]:.3g})", (bar.get_x() + bar.get_width() / 2, bar.get_height()),
                    ha="center", va="bottom", fontsize=7)  # fmt: skip
    ax.axhline(1.0, color="k", lw=0.8)
    ax.set_xticks(range(len(shown)), shown, rotation=20)
    ax.set_ylabel("best / base [-]")
    ax.set_ylim(0, max(ratios + [1.0]) * 1.25)
    ax.set_title(f"minimised {report['objective']}: best design (base design) [N m, J, W, -, m$^2$ rad]; "
                 "blue: better, red: worse", fontsize=9)  # fmt: skip
    return figure


_TASK_COLOURS = {1: "#e8e8e8", 2: "#ff8c00", 3: "#d62728"}
"""A template map's classes other than regular: unreachable grey, inverse-singular orange, direct-singular red."""


def task_map_figure(maps: list, axes_values: list[np.ndarray], labels: tuple[str, str], titles: list[str],
                    path: np.ndarray | None, tolerance: float, heading: str) -> Figure:  # fmt: skip
    """Panels of 2-coordinate task maps (closedloop TaskMap, C order over ``axes_values``): kappa where regular,
    a colour per other class, and the trajectory's path in magenta."""
    from ..closedloop._workspace import CLASSES as TASK_CLASSES

    u, w = axes_values
    cols = min(3, len(maps))
    rows = math.ceil(len(maps) / cols)
    figure = Figure(figsize=(4.0 * cols + 1.0, 3.8 * rows + 0.9), layout="constrained")
    panels = np.atleast_1d(figure.subplots(rows, cols, sharex=True, sharey=True, squeeze=False)).ravel()
    extent = (u[0], u[-1], w[0], w[-1])
    colours = ListedColormap([(1, 1, 1, 0), _TASK_COLOURS[1], _TASK_COLOURS[2], _TASK_COLOURS[3]])
    image = None
    for ax, m, title in zip(panels, maps, titles):
        shape = (len(u), len(w))
        klass = m.klass.reshape(shape).T
        kappa = np.where(m.regular, m.conditioning, np.nan).reshape(shape).T
        image = ax.imshow(kappa, origin="lower", extent=extent, aspect="auto", cmap="viridis", vmin=0.0, vmax=1.0)
        ax.imshow(np.where(klass == 0, np.nan, klass), origin="lower", extent=extent, aspect="auto", cmap=colours,
                  vmin=-0.5, vmax=3.5, interpolation="nearest")  # fmt: skip
        if path is not None:
            ax.plot(path[:, 0], path[:, 1], color="w", lw=3.0)
            ax.plot(path[:, 0], path[:, 1], color="#e6007e", lw=1.5)
        ax.set_title(f"{title}: {100 * np.mean(m.regular):.0f} % regular", fontsize=10)
        ax.set_aspect("equal")
    for ax in panels[len(maps):]:
        ax.set_visible(False)
    for ax in panels[(rows - 1) * cols:]:
        ax.set_xlabel(labels[0])
    for ax in panels[::cols]:
        ax.set_ylabel(labels[1])
    figure.colorbar(image, ax=list(panels[: len(maps)]), label=r"conditioning index $\kappa$ = 1/cond(T G) [-]", shrink=0.8)
    handles = [Patch(color=_TASK_COLOURS[k], label=TASK_CLASSES[k] + (f" ($\\kappa$ < {tolerance:g})" if k > 1 else ""))
               for k in (1, 2, 3)]  # fmt: skip
    figure.legend(handles=handles, loc="outside lower center", ncols=3, fontsize=8, frameon=False)
    figure.suptitle(heading, fontsize=10)
    return figure


def objectives_figure(records: list[dict[str, Any]], pareto: list[dict[str, Any]], senses: dict[str, str],
                      feasible_ids: set[int], chosen: dict[str, Any] | None = None) -> Figure:  # fmt: skip
    """The first two objectives of every evaluated design: feasible ones coloured by margin, infeasible ones hollow,
    the Pareto set joined in magenta and the chosen design starred."""
    (fx, sx), (fy, sy) = list(senses.items())[:2]
    figure = Figure(figsize=(7.5, 5.0), layout="constrained")
    ax = figure.subplots()
    ok = [r for r in records if r["status"] == "ok"]
    feasible = [r for r in ok if r["id"] in feasible_ids]
    infeasible = [r for r in ok if r["id"] not in feasible_ids]
    if infeasible:
        ax.scatter([r[fx] for r in infeasible], [r[fy] for r in infeasible], s=24, facecolors="none", edgecolors="0.55",
                   linewidths=0.8, label="infeasible (margin, box, torque or linear constraint)")  # fmt: skip
    if feasible:
        points = ax.scatter([r[fx] for r in feasible], [r[fy] for r in feasible], c=[r["margin"] for r in feasible],
                            cmap="viridis", s=28, edgecolors="k", linewidths=0.3, label="feasible")  # fmt: skip
        figure.colorbar(points, ax=ax, label=r"least $\kappa$ along the trajectory [-]")
    ax.plot([r[fx] for r in pareto], [r[fy] for r in pareto], "-o", color="#e6007e", ms=4, lw=1.5, label=f"Pareto set ({len(pareto)})")
    if chosen is not None:
        ax.plot(chosen[fx], chosen[fy], "*", color="#e6007e", ms=15, mec="k", label="chosen (knee)")
    ax.set_xlabel(f"{fx} ({sx}imise)")
    ax.set_ylabel(f"{fy} ({sy}imise)")
    failed = len(records) - len(ok)
    ax.set_title(f"{len(records)} designs evaluated, {len(feasible)} feasible, {failed} failed (not shown)", fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    return figure
