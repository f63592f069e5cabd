"""Plots as PNG bytes (matplotlib, Agg backend: no screen needed)."""
from __future__ import annotations

import io

__all__ = ["plot_trajectory"]


def _figure(rows: int, cols: int = 1, height: float = 2.4):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(rows, cols, figsize=(9, height * rows), sharex=True, squeeze=False)
    return plt, fig, axes


def _png(plt, fig) -> bytes:
    buf = io.BytesIO()
    fig.tight_layout()
    fig.savefig(buf, format="png", dpi=110, metadata={"Software": None})
    plt.close(fig)
    return buf.getvalue()


def plot_trajectory(traj) -> bytes:
    """The paper's Fig. 2: positions, velocities and accelerations of the joints."""
    plt, fig, axes = _figure(3)
    for ax, data, label in zip(axes[:, 0], (traj.q, traj.qd, traj.qdd),
                               ("q [rad]", "qd [rad/s]", "qdd [rad/s^2]")):
        for k, name in enumerate(traj.joint_names):
            ax.plot(traj.t, data[:, k], label=name, lw=1.2)
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
    axes[0, 0].legend(ncol=len(traj.joint_names), fontsize=8, loc="upper right")
    axes[0, 0].set_title(f"Joint trajectories: motion '{traj.motion}', scenario '{traj.scenario.name}'")
    axes[-1, 0].set_xlabel("t [s]")
    return _png(plt, fig)
