"""Thesis-style figures of simulated flights (Figs. 3.8-3.13, 5.5-5.25), PNG via matplotlib Agg.

With several results (``--compare``) the runs are overlaid, as the thesis' "proposed vs standard
backstepping" figures.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from offboard.sim.closed_loop import SimResult

COLOURS = ("tab:red", "tab:blue", "tab:orange", "tab:purple", "tab:brown", "tab:olive")


def _label(r: SimResult) -> str:
    return f"{r.metrics['controller']}/{r.metrics['observer']}"


def _decimate(r: SimResult, max_points: int = 4000) -> dict[str, np.ndarray]:
    s = r.series
    step = max(1, len(s["t"]) // max_points)
    return {k: v[::step] for k, v in s.items() if k in _STEP_KEYS}


_STEP_KEYS = ("t", "p", "v", "euler", "forces", "thrust", "p_ref", "d_true", "d_hat")


Run = tuple[SimResult, dict[str, np.ndarray]]  # a result and its decimated series


def _axis_rows(
    axes: Any, ylabels: list[str], name: str, title: str, legend_loc: str | None
) -> None:
    """The labels, grid, legend and title of a column of per-axis plots."""
    for ax, ylabel in zip(axes, ylabels, strict=True):
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
    if legend_loc is None:
        axes[0].legend(fontsize=8)
    else:
        axes[0].legend(loc=legend_loc, fontsize=8)
    axes[-1].set_xlabel("t (s)")
    axes[0].figure.suptitle(f"{name}: {title}")


def _position(name: str, runs: list[Run]) -> Any:
    """Position vs reference per axis (Fig. 3.8 / 5.8-5.16)."""
    fig, axes = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    s0 = runs[0][1]
    for i, ax in enumerate(axes):
        ax.plot(s0["t"], s0["p_ref"][:, i], color="tab:green", lw=2, label="reference")
        for j, (r, s) in enumerate(runs):
            ax.plot(s["t"], s["p"][:, i], color=COLOURS[j % 6], lw=1, label=_label(r))
    _axis_rows(axes, [f"{c} (m)" for c in "xyz"], name, "position tracking", "best")
    return fig


def _path3d(name: str, runs: list[Run]) -> Any:
    """3-D path (Fig. 3.9)."""
    fig = plt.figure(figsize=(6, 5))
    ax3 = fig.add_subplot(projection="3d")
    s0 = runs[0][1]
    ax3.plot(s0["p_ref"][:, 0], s0["p_ref"][:, 1], s0["p_ref"][:, 2], color="tab:green",
             lw=2, label="reference")
    for j, (r, s) in enumerate(runs):
        ax3.plot(s["p"][:, 0], s["p"][:, 1], s["p"][:, 2], color=COLOURS[j % 6], lw=1,
                 label=_label(r))
    ax3.set_xlabel("x (m)")
    ax3.set_ylabel("y (m)")
    ax3.set_zlabel("z (m)")
    ax3.legend(fontsize=8)
    return fig


def _position_errors(name: str, runs: list[Run]) -> Any:
    """Position errors (Fig. 3.10)."""
    fig, axes = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    for i, ax in enumerate(axes):
        for j, (r, s) in enumerate(runs):
            ax.plot(s["t"], s["p_ref"][:, i] - s["p"][:, i], color=COLOURS[j % 6], lw=1,
                    label=_label(r))
    _axis_rows(axes, [f"e_{c} (m)" for c in "xyz"], name, "position errors", None)
    return fig


def _attitude(name: str, runs: list[Run]) -> Any:
    """Attitude vs commanded (Fig. 3.11 / 3.12)."""
    fig, axes = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    for j, (r, s) in enumerate(runs):
        t_o, e_cmd = r.series["t_outer"], r.series["euler_cmd"]
        step = max(1, len(t_o) // 4000)
        for i, ax in enumerate(axes):
            if j == 0:
                ax.plot(t_o[::step], e_cmd[::step, i], color="tab:green", lw=2, label="reference")
            ax.plot(s["t"], s["euler"][:, i], color=COLOURS[j % 6], lw=1, label=_label(r))
    labels = [f"{a} (rad)" for a in ("roll", "pitch", "yaw")]
    _axis_rows(axes, labels, name, "attitude tracking", None)
    return fig


def _inputs(name: str, runs: list[Run]) -> Any:
    """Inputs: rotor forces (Fig. 3.13)."""
    fig, axes = plt.subplots(len(runs), 1, figsize=(8, 3 * len(runs)), squeeze=False)
    for j, (r, s) in enumerate(runs):
        ax = axes[j][0]
        for i in range(4):
            ax.plot(s["t"], s["forces"][:, i], lw=1, label=f"f{i + 1}")
        ax.set_ylabel("rotor force (N)")
        ax.set_title(_label(r), fontsize=9)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, ncol=4)
    axes[-1][0].set_xlabel("t (s)")
    return fig


_D_LABELS = ("d_x (m/s²)", "d_y (m/s²)", "d_z (m/s²)",
             "d_roll (rad/s²)", "d_pitch (rad/s²)", "d_yaw (rad/s²)")


def _disturbances(name: str, runs: list[Run]) -> Any:
    """Disturbance estimate vs truth (Figs. 5.5-5.7); None without an observer."""
    with_obs = [(r, s) for r, s in runs if r.metrics["observer"] != "none"]
    if not with_obs:
        return None
    fig, axes = plt.subplots(3, 2, figsize=(11, 7), sharex=True)
    s0 = with_obs[0][1]
    for i in range(6):
        ax = axes[i % 3][i // 3]
        ax.plot(s0["t"], s0["d_true"][:, i], color="tab:green", lw=2, label="true")
        for j, (r, s) in enumerate(with_obs):
            ax.plot(s["t"], s["d_hat"][:, i], color=COLOURS[j % 6], lw=1, label=_label(r))
        ax.set_ylabel(_D_LABELS[i], fontsize=8)
        ax.grid(alpha=0.3)
    axes[0][0].legend(fontsize=8)
    fig.suptitle(f"{name}: disturbance estimates")
    return fig


# file stem -> figure, in the order written
_FIGURES = (
    ("position", _position),
    ("path3d", _path3d),
    ("position-errors", _position_errors),
    ("attitude", _attitude),
    ("inputs", _inputs),
    ("disturbances", _disturbances),
)


def write_figures(scenario: Any, results: list[SimResult], out_dir: str | Path) -> list[Path]:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    name = scenario.name
    runs = [(r, _decimate(r)) for r in results]
    paths: list[Path] = []
    for stem, figure in _FIGURES:
        fig = figure(name, runs)
        if fig is not None:
            paths.append(save_png(fig, out / f"{name}-{stem}.png"))
    return paths


def save_png(fig: Any, path: Path) -> Path:
    """Lay out, write (110 dpi) and close ``fig``."""
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
