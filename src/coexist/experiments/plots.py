"""The paper's Fig. 5 (four panels over time) and Figs. 4/6-like camera snapshots."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from coexist._plotting import panel_grid, pyplot
from coexist.control.contact_controller import ControlState
from coexist.depth.camera import Camera

STATE_NAMES = [s.value for s in ControlState]


def plot_fig5(log: dict[str, np.ndarray], path: Path, title: str = "") -> Path:
    """End-effector position (and desired), contact force (estimated, and true dashed),
    admittance error, and the controller state, like the paper's Fig. 5."""
    plt = pyplot()
    t = log["t"]
    fig, ax = plt.subplots(4, 1, figsize=(11, 10), sharex=True)
    colors = ["tab:red", "tab:green", "tab:blue"]
    for i, c in enumerate("xyz"):
        ax[0].plot(t, log["x"][:, i], color=colors[i], label=f"$x_{c}$")
        ax[0].plot(t, log["x_d"][:, i], color=colors[i], ls=":", lw=1)
    ax[0].set_ylabel("end effector [m]")
    ax[0].legend(loc="upper right", ncol=3, fontsize=8)
    for i, c in enumerate("xyz"):
        ax[1].plot(t, log["force_est"][:, i], color=colors[i], label=rf"$\hat F_{c}$")
        ax[1].plot(t, log["force_true"][:, i], color=colors[i], ls="--", lw=0.8, alpha=0.7)
    ax[1].set_ylabel("contact force [N]")
    ax[1].legend(
        loc="upper right", ncol=3, fontsize=8, title="dashed: simulator truth", title_fontsize=7
    )
    for i, c in enumerate("xyz"):
        ax[2].plot(t, log["admittance_error"][:, i], color=colors[i], label=f"$e_{c}$")
    ax[2].set_ylabel("admittance error [m]")
    ax[2].legend(loc="upper right", ncol=3, fontsize=8)
    ax[3].step(t, log["state"], where="post", color="k")
    ax[3].set_yticks(range(len(STATE_NAMES)), STATE_NAMES)
    ax[3].set_ylabel("state")
    ax[3].set_xlabel("t [s]")
    for a in ax:
        a.grid(alpha=0.3)
    fig.suptitle(title or "coexist run")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def plot_snapshots(snaps: list[dict[str, Any]], camera: Camera, path: Path) -> Path | None:
    """Camera images at chosen moments with the contact point (circle) and force (arrow)."""
    if not snaps:
        return None
    plt = pyplot()
    fig, axes = panel_grid(len(snaps))
    for ax, s in zip(axes, snaps, strict=True):
        ax.imshow(s["rgb"])
        label = f"t = {s['t']:.2f} s, {s['state']}"
        if s["point"] is not None:
            u, v, _ = camera.project(s["point"][None])[0]
            ax.plot(u, v, "o", ms=9, mfc="none", mec="yellow", mew=2)
            f = s["force"]
            if np.linalg.norm(f) > 0.5:
                tip = camera.project((s["point"] + 0.01 * f)[None])[0]
                ax.annotate(
                    "",
                    xy=(tip[0], tip[1]),
                    xytext=(u, v),
                    arrowprops={"arrowstyle": "->", "color": "cyan", "lw": 2},
                )
            label += f"\n{s['link']}, |F| = {np.linalg.norm(f):.1f} N"
        ax.set_title(label, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return path
