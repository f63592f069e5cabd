"""The coupled closed loop's poles against the paper's per-joint design, along a motion.

    python -m benchmarks.linearise                 # the SDT, typical motion; writes linearise_results.md
    python -m benchmarks.linearise --points 20

The paper tunes each joint alone (eqs. 6-8): a double integrator of inertia J_eff,max
under PD, critically damped at omega_n = omega_r / 2.  Here, at points of each
scenario's motion, ``sdt_sym.control.linearise.linearise`` gives the coupled
motor-side plant about the point (the chain's inertia coupling, gravity's stiffness,
the velocity terms, the rotors and the viscous friction) closed by the same gains
(``tune`` on that scenario's motion, as ``run_scenario`` does), and
``compare_with_per_joint`` sets its eigenvalues beside the per-joint loops (6) at
J_eff(q) of eq. (4).  The discrete loop is the zero-order-hold plant at the motion's
interpolation period closed by the sampled controller.  Not a timing: a model check.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from sdt_sym import load_dynamics, load_model
from sdt_sym.control.linearise import compare_with_per_joint, linearise
from sdt_sym.control.tuning import tune
from sdt_sym.files import atomic_write
from sdt_sym.model.motion import SCENARIOS, load_motion, sample

HERE = Path(__file__).resolve().parent


def study(model, dyn, program, scenario: str, points: int) -> dict:
    traj = sample(program, model.joint_names, scenario)
    rows = tune(dyn.effective_inertia(traj.q), traj.t, model.joint_names, model.lowest_natural_frequency)
    kp, kd = np.array([r.kp for r in rows]), np.array([r.kd for r in rows])
    idx = np.unique(np.linspace(0, len(traj.t) - 1, points).astype(int))
    out = {"wn_min": np.inf, "wn_max": 0.0, "zeta_min": np.inf, "rho_max": 0.0, "coupling_max": 0.0,
           "pj_wn_min": np.inf, "pj_wn_max": 0.0, "pj_zeta_min": np.inf, "at_wn_max": None, "at_zeta_min": None}
    for i in idx:
        lin = linearise(model, dyn, traj.q[i], traj.qd[i], traj.qdd[i], period=traj.period, kp=kp, kd=kd)
        c = compare_with_per_joint(model, dyn, lin, kp, kd)
        wns = c["natural_frequencies"]
        zs = [z for p, _, z in c["coupled"] if abs(p.imag) > 1e-9 * abs(p)] or [1.0]
        rates = [w for _, w, _ in c["coupled"]]
        if max(wns) > out["wn_max"]:
            out["wn_max"], out["at_wn_max"] = max(wns), float(traj.t[i])
        if min(zs) < out["zeta_min"]:
            out["zeta_min"], out["at_zeta_min"] = min(zs), float(traj.t[i])
        out["wn_min"] = min(out["wn_min"], min(wns))
        out["rate_min"] = min(out.get("rate_min", np.inf), min(rates))
        out["rate_max"] = max(out.get("rate_max", 0.0), max(rates))
        out["rho_max"] = max(out["rho_max"], c["spectral_radius"])
        out["coupling_max"] = max(out["coupling_max"], c["coupling"])
        out["pj_wn_min"] = min(out["pj_wn_min"], min(w for w, _ in c["per_joint"]))
        out["pj_wn_max"] = max(out["pj_wn_max"], max(w for w, _ in c["per_joint"]))
        out["pj_zeta_min"] = min(out["pj_zeta_min"], min(z for _, z in c["per_joint"]))
    out["points"] = len(idx)
    out["period"] = traj.period
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.linearise", description=__doc__.splitlines()[0])
    ap.add_argument("--points", type=int, default=60, help="points per scenario's motion (default 60)")
    ap.add_argument("--out", type=Path, default=HERE / "linearise_results.md")
    args = ap.parse_args(argv)
    model = load_model("sdt")
    dyn = load_dynamics("sdt")
    program = load_motion("typical", model.joint_names)
    wr = model.lowest_natural_frequency
    cmd = "python -m benchmarks.linearise" + (f" --points {args.points}" if args.points != 60 else "")
    lines = ["# The coupled closed loop against the per-joint design (SDT, typical motion)", "",
             f"Reproduce: `{cmd}` (from the repository root).", "",
             f"omega_r = {wr:g} rad/s (the model's `[structure] lowest_natural_frequency`); the paper's rule puts "
             f"every joint's loop at omega_n = omega_r / 2 = {wr / 2:g} rad/s, critically damped, at J_eff,max. "
             "Per joint: the loops (6) at J_eff(q) of eq. (4) along the motion. Coupled: the eigenvalues of the "
             "linearised motor-side plant closed by the same K_P, K_D (continuous): its undamped natural "
             "frequencies (square roots of the eigenvalues of (D + diag(J_m r^2))^-1 (diag(K_P r^2) + dtau/dq)), "
             "the smallest zeta = -Re p / |p| of its complex poles, and the range of |p| over all its poles (an "
             "overdamped mode's two real poles, whose product is its omega_n^2); rho: the largest |eigenvalue| of "
             "the discrete loop (zero-order hold at the interpolation period). Coupling: the largest "
             "|d_jk / (r_j r_k)| / sqrt(J_eff,j J_eff,k), j != k.", "",
             "| scenario | points | per joint: omega_n [rad/s] | per joint: zeta min | coupled: omega_n [rad/s] "
             "| coupled omega_n max / omega_r | coupled: zeta min (complex poles) | coupled: \\|p\\| [rad/s] "
             "| rho max (T) | coupling max |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for sc in SCENARIOS:
        print(f"linearise: {sc}", file=sys.stderr)
        r = study(model, dyn, program, sc, args.points)
        lines.append(f"| {sc} | {r['points']} | {r['pj_wn_min']:.1f} - {r['pj_wn_max']:.1f} | {r['pj_zeta_min']:.3f} "
                     f"| {r['wn_min']:.1f} - {r['wn_max']:.1f} (max at t = {r['at_wn_max']:.2f} s) "
                     f"| {r['wn_max'] / wr:.2f} | {r['zeta_min']:.3f} (at t = {r['at_zeta_min']:.2f} s) "
                     f"| {r['rate_min']:.1f} - {r['rate_max']:.1f} "
                     f"| {r['rho_max']:.4f} ({r['period'] * 1e3:g} ms) | {r['coupling_max']:.3f} |")
    lines.append("")
    text = "\n".join(lines)
    print(text)
    atomic_write(args.out, text)
    print(f"wrote {args.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
