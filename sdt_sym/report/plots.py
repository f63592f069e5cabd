"""Plots as PNG bytes (matplotlib, Agg backend: no screen needed)."""
from __future__ import annotations

import io

import numpy as np

from sdt_sym.version import require

__all__ = ["CUEING_FIGURES", "figure", "plot_cues", "plot_cueing", "plot_errors", "plot_structural", "plot_tracking",
           "plot_trajectory", "png", "scenario_files"]


def figure(rows: int, cols: int = 1, height: float = 2.4, sharex: bool = True):
    """matplotlib (Agg) and a new figure of ``rows`` x ``cols`` axes 9 in wide: ``(plt, fig, axes)``."""
    require("report", "matplotlib", needed_for="plotting")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(rows, cols, figsize=(9, height * rows), sharex=sharex, squeeze=False)
    return plt, fig, axes


def png(plt, fig) -> bytes:
    """The figure as PNG bytes (no software stamp, so the same plot gives the same bytes); closes it."""
    buf = io.BytesIO()
    fig.tight_layout()
    fig.savefig(buf, format="png", dpi=110, metadata={"Software": None})
    plt.close(fig)
    return buf.getvalue()


def plot_trajectory(traj) -> bytes:
    """The paper's Fig. 2: positions, velocities and accelerations of the joints."""
    plt, fig, axes = figure(3)
    for ax, data, label in zip(axes[:, 0], (traj.q, traj.qd, traj.qdd),
                               ("q [rad]", "qd [rad/s]", "qdd [rad/s^2]")):
        for k, name in enumerate(traj.joint_names):
            ax.plot(traj.t, data[:, k], label=name, lw=1.2)
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
    axes[0, 0].legend(ncol=len(traj.joint_names), fontsize=8, loc="upper right")
    axes[0, 0].set_title(f"Joint trajectories: motion '{traj.motion}', scenario '{traj.scenario.name}'")
    axes[-1, 0].set_xlabel("t [s]")
    return png(plt, fig)


def plot_tracking(res, key: str = "pd", title: str | None = None) -> bytes:
    """The paper's Fig. 5: reference and actual position of every joint."""
    run = res.runs[key]
    names = res.traj.joint_names
    plt, fig, axes = figure(len(names), height=2.0)
    for k, (ax, name) in enumerate(zip(axes[:, 0], names)):
        ax.plot(run.t, run.q_ref[:, k], color="tab:blue", lw=2.2, label="reference q_r")
        ax.plot(run.t, run.q[:, k], color="tab:red", lw=0.9, ls="--", label="actual q")
        ax.set_ylabel(f"{name} [rad]")
        ax.grid(True, alpha=0.3)
    axes[0, 0].legend(fontsize=8, loc="upper right")
    axes[0, 0].set_title(title or f"Position tracking, {key.upper()}, {res.plant} plant, scenario '{res.name}'")
    axes[-1, 0].set_xlabel("t [s]")
    return png(plt, fig)


def plot_errors(res, series, title: str) -> bytes:
    """Errors e = q_r - q per joint for several runs: ``series`` = [(key, label, colour)]
    (the paper's Figs. 6-9)."""
    names = res.traj.joint_names
    plt, fig, axes = figure(len(names), height=2.0)
    for k, (ax, name) in enumerate(zip(axes[:, 0], names)):
        for key, label, colour in series:
            run = res.runs[key]
            ax.plot(run.t, 1e3 * run.error[:, k], color=colour, lw=0.9, label=label)
        ax.set_ylabel(f"e {name} [mrad]")
        ax.grid(True, alpha=0.3)
    axes[0, 0].legend(fontsize=8, loc="upper right", ncol=len(series))
    axes[0, 0].set_title(title)
    axes[-1, 0].set_xlabel("t [s]")
    return png(plt, fig)


def plot_structural(study: list[dict], joint: int, joint_name: str) -> bytes:
    """Step responses of the load side with a structural mode, per omega_n / omega_r."""
    plt, fig, axes = figure(1, height=3.4)
    ax = axes[0, 0]
    for row in study:
        t, y = row["step_t"], row["step_load"][:, joint]
        ax.plot(t, y / row["step_size"], lw=1.1, label=f"omega_n = {row['ratio']:g} omega_r")
    ax.set_xlabel("t [s]")
    ax.set_ylabel(f"{joint_name} load angle / step")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title("Step response with a structural mode at omega_r (PD on the drive side, LTI plant)")
    return png(plt, fig)


def scenario_files(res, joints) -> dict[str, bytes | str]:
    """The CSV (10 significant digits) and the plots of one scenario, by file name; ``joints``, the
    model's, name the CSV's units (t [s], q_ref and e per joint [rad or m], motor torques [N m], the
    mask of saturated joints per run)."""
    from sdt_sym.model.joints import csv_columns

    keys = list(res.runs)
    first = res.runs[keys[0]]
    cols, header = [first.t, first.q_ref], ["t_s"] + csv_columns("q_ref", joints)
    for key in keys:
        run = res.runs[key]
        cols += [run.error, run.tau_motor, run.saturation[:, None]]
        header += csv_columns(f"e_{key}", joints) + csv_columns(f"{key}_tau_m", joints) + [f"saturation_mask_{key}"]
    buf = io.StringIO()
    np.savetxt(buf, np.column_stack(cols), fmt="%.10g", delimiter=",", header=",".join(header), comments="")
    files = {f"{res.name}.csv": buf.getvalue()}
    files[f"{res.name}_tracking.png"] = plot_tracking(res, "pd")
    title = (f"Errors, PD (blue) and CTC (red), A = {res.A:g}, omega_D = {res.omega_d:g} rad/s, "
             f"{res.plant} plant, scenario '{res.name}'")
    files[f"{res.name}_errors_pd_ctc.png"] = plot_errors(res, [("pd", "PD", "tab:blue"), ("ctc", "CTC", "tab:red")],
                                                         title)
    if "pd_jmin" in res.runs:
        files[f"{res.name}_errors_jmax_jmin.png"] = plot_errors(
            res, [("pd", "J_eff,max", "tab:blue"), ("pd_jmin", "J_eff,min", "tab:red")],
            f"Errors with PD, LTI plant at J_eff,max (blue) and J_eff,min (red), scenario '{res.name}'")
    return files


def plot_cues(cues, segment_cues, thresholds, title: str = "") -> bytes:
    """Pilot cues over time in the head frame H (x forward, y right, z head to seat): Gx, Gy,
    Gz and the G level (+Gz headward, +1 at rest), the roll, pitch and yaw rates p, q, r and
    their derivatives, with the perception thresholds drawn (dashed) and the segments where a
    sense gets a sub-threshold stimulus shaded (canals on the rotation panels, otoliths on the
    G panel)."""
    plt, fig, axes = figure(3, height=2.6)
    deg = 180 / np.pi
    t = cues.t
    ax = axes[0, 0]
    for i, c in enumerate("xyz"):
        ax.plot(t, cues.g_vector[:, i], lw=1.0, label=f"G{c}")
    ax.plot(t, cues.g_level, color="k", lw=1.4, label="G level")
    ax.set_ylabel("G-vector, frame H [g]")
    panels = [(axes[1, 0], cues.angular_velocity * deg, np.linalg.norm(cues.angular_velocity, axis=1) * deg,
               thresholds.angular_velocity * deg, "head rates, frame H [deg/s]",
               ("p (roll)", "q (pitch)", "r (yaw)", "|omega|")),
              (axes[2, 0], cues.angular_acceleration * deg, np.linalg.norm(cues.angular_acceleration, axis=1) * deg,
               thresholds.angular_acceleration * deg, "head angular acceleration, H [deg/s^2]",
               ("dp/dt (roll)", "dq/dt (pitch)", "dr/dt (yaw)", "|alpha|"))]
    for ax, vec, norm, th, label, names in panels:
        for i in range(3):
            ax.plot(t, vec[:, i], lw=1.0, label=names[i])
        ax.plot(t, norm, color="k", lw=1.4, label=names[3])
        ax.axhline(th, color="tab:red", ls="--", lw=1.0, label=f"threshold {th:.3g}")
        ax.axhline(-th, color="tab:red", ls="--", lw=1.0)
        ax.set_ylabel(label)
    for row, sub, what in ((0, "force_sub", "otoliths"), (1, "rotation_sub", "canals"), (2, "rotation_sub", "canals")):
        label = f"sub-threshold ({what})"
        for sc in segment_cues:
            if getattr(sc, sub):
                axes[row, 0].axvspan(sc.t_start, sc.t_end, color="tab:green", alpha=0.12, lw=0, label=label)
                label = None
    for ax in axes[:, 0]:
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7, loc="upper right", ncol=3)
    axes[0, 0].set_title((title or f"Pilot cues at '{cues.point}'") + " (head frame H)")
    axes[-1, 0].set_xlabel("t [s]")
    return png(plt, fig)


#: The figures of :func:`plot_cueing`: file stem, the score's channel keys on its panels.
CUEING_FIGURES = (("perceived_roll", ("perceived_roll_rate", "perceived_roll")),
                  ("perceived_pitch", ("perceived_pitch_rate", "perceived_pitch")),
                  ("perceived_yaw", ("perceived_yaw_rate",)),
                  ("specific_force", ("Gx", "Gy", "Gz")))


def plot_cueing(score, keys, title: str = "") -> bytes:
    """The SDT's perception against the flight's along one axis (a :class:`sdt_sym.control.cueing.Score`):
    per channel in ``keys`` one panel, the flight's perception (black) with its detection band (+- the
    threshold, shaded) and the SDT's (blue), head frame H (x forward, y right, z head to seat)."""
    by_key = {c.key: c for c in score.channels}
    plt, fig, axes = figure(len(keys), height=2.4)
    for ax, key in zip(axes[:, 0], keys):
        c = by_key[key]
        a, b = score.flight[key], score.sdt[key]
        ax.fill_between(score.t, a - c.threshold, a + c.threshold, color="0.8", lw=0,
                        label=f"flight +- threshold {c.threshold:.3g} {c.unit}")
        ax.plot(score.t, a, color="k", lw=1.3, label="flight")
        ax.plot(score.t, b, color="tab:blue", lw=1.1, label=f"SDT (within {100 * c.within:.0f} % of the time)")
        ax.set_ylabel(f"{c.label}, H [{c.unit}]", fontsize=8)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7, loc="upper right")
    # a title from a file name: "$" shown as it is, not as matplotlib's mathtext
    axes[0, 0].set_title((title or "Perceived in the SDT against the flight (head frame H)").replace("$", r"\$"))
    axes[-1, 0].set_xlabel("t from the flight's first sample [s]")
    return png(plt, fig)
