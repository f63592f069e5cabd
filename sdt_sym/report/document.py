"""`sdt-gen report`: the paper's results reproduced, in Markdown and in HTML.

Every number in the report is computed in the run that writes it: Table 1 from the
generated effective inertias, Figs. 5-9 from the compiled closed-loop engine, the
findings from those simulated errors.  The paper's own values (Table 1, A, omega_D)
come from :data:`~sdt_sym.control.tuning.PAPER_TABLE1` and the scenarios; its
figures carry no numbers, so their findings are compared in words, with ours in
numbers.  The document is a list of blocks rendered twice: Markdown (plots as PNG
files beside it) and HTML (plots embedded).
"""
from __future__ import annotations

import base64
import html
import time
from pathlib import Path

import numpy as np

from sdt_sym.version import __version__
from sdt_sym.model.robot import with_payload
from sdt_sym.control.closedloop import END_TOLERANCE, HOLD_SECONDS, RUN_LABELS, run_scenario, structural_study, torque_exceedances
from sdt_sym.report.plots import plot_errors, plot_structural, plot_tracking, plot_trajectory
from sdt_sym.files import check_result_folder, write_result_folder
from sdt_sym.model.motion import SCENARIOS, load_motion, sample

__all__ = ["build_report", "findings", "write_report"]

PAPER_FIGS = {"nominal": "Fig. 7", "vel_x20": "Fig. 8", "acc_x50": "Fig. 9"}
PAPER_SAYS = {
    "nominal": "errors of computed torque insignificantly differ from PD; in some segments they are slightly larger",
    "vel_x20": "errors of computed torque are significantly smaller",
    "acc_x50": "computed torque is compared with PD (the conclusion: significant improvement at higher speeds)",
}


def findings(lti: dict) -> dict:
    """The paper's comparisons as numbers, from LTI results keyed by scenario.

    Per scenario: ``ratio_max`` and ``ratio_rms`` = PD / CTC per joint (> 1: CTC
    better), ``ctc_worse_share`` = share of periods with |e_CTC| > |e_PD| per joint,
    ``full_ratio_max`` = CTC (T^_L) / CTC (inverse dynamics).
    """
    out = {}
    for name, res in lti.items():
        pd, ctc, full = res.runs["pd"], res.runs["ctc"], res.runs["ctc_full"]
        out[name] = {
            "ratio_max": (pd.max_abs_error / ctc.max_abs_error).tolist(),
            "ratio_rms": (pd.rms_error / ctc.rms_error).tolist(),
            "ctc_worse_share": np.mean(np.abs(ctc.error) > np.abs(pd.error), axis=0).tolist(),
            "full_ratio_max": (ctc.max_abs_error / full.max_abs_error).tolist(),
        }
    return out


def _fmt(x: float, digits: int = 4) -> str:
    return f"{x:.{digits}g}"


def _mrad(v) -> list[str]:
    return [f"{1e3 * x:.4f}" for x in v]


def _error_rows(lead: list[str], res, keys=("pd", "ctc", "ctc_full"), label=lambda key: key) -> list[list[str]]:
    """Table rows ``lead + [run] + max |e| per joint + saturated periods + settles`` for runs of one scenario."""
    return [lead + [label(key)] + _mrad(res.runs[key].max_abs_error)
            + [str(int(np.count_nonzero(res.runs[key].saturation))), _settles(res, key)] for key in keys]


def _settles(res, key) -> str:
    """'yes', or how far off the worst joint still is after the hold."""
    c = res.checks[key]
    if c.settled:
        return "yes"
    k = int(np.argmax(c.error_after_hold))
    return f"no ({c.error_after_hold[k]:.3g} off after {c.hold_seconds:g} s)"


def _torque_sentence(res, model) -> str:
    """What the runs of one scenario ask of the motors against their ratings, in words."""
    over = [x for x in torque_exceedances(res, model) if not x["saturated"]]
    if not over:
        return ""
    return (" These runs ask more motor torque than rated: " + "; ".join(
        f"`{x['joint']}` up to {x['peak']:.4g} N m against {x['rating']:.4g} N m ({x['peak'] / x['rating']:.2f}x)"
        for x in over) + ". The LTI plant does not saturate, so its errors here assume torque the motors do not "
                         "have; the nonlinear plant below clips at the ratings.")


def _not_holding(res, model, keys=("pd", "ctc", "ctc_full")) -> list[str]:
    """The runs of ``res`` that do not settle after the reference stops, each in words."""
    out = []
    for key in keys:
        c = res.checks[key]
        if not c.settled:
            k = int(np.argmax(c.error_after_hold))
            name, unit = model.joints[k].name, model.joints[k].unit
            out.append(f"{RUN_LABELS.get(key, key)}: `{name}` {c.error_at_stop[k]:.3g} {unit} off its target when "
                       f"the reference stops and {c.error_after_hold[k]:.3g} {unit} off {c.hold_seconds:g} s later")
    return out


def build_report(model, motion: str = "typical", log=None):
    """Run everything and return ``(blocks, figures, data)``."""
    from sdt_sym.control.tuning import tuning_result
    from sdt_sym.control.generated import dynamics_for

    say = log or (lambda msg: None)
    names = list(model.joint_names)
    if model.lowest_natural_frequency is None:
        raise ValueError(f"{model.source}: [structure] lowest_natural_frequency is needed for the report")
    limits = {j.name: j.q_limits for j in model.joints}
    prog = load_motion(motion, model.joint_names, limits)
    dyn = dynamics_for(model)
    wr = model.lowest_natural_frequency
    figs: dict[str, bytes] = {}
    B: list[tuple] = []
    P = lambda text: B.append(("p", text))          # noqa: E731
    H = lambda level, text: B.append(("h", level, text))   # noqa: E731
    T = lambda head, rows: B.append(("table", head, rows))  # noqa: E731

    def F(key: str, png: bytes, caption: str):
        figs[key] = png
        B.append(("img", key, caption))

    t_start = time.perf_counter()
    H(1, f"{model.title or model.name}: the paper's results, reproduced")
    P(f"Model `{model.name}` ({model.n} DoF: {', '.join(names)}), motion `{prog.name}`, generated with sdt-sym "
      f"{__version__}. Every number below is computed by this run (`sdt-gen report`); the paper's values stand "
      f"beside ours in brackets wherever it prints numbers. Its Figs. 5-9 are plots without numbers, so their "
      f"findings are compared in words, ours in numbers. Errors are e = q_r - q in mrad.")

    # --------------------------------------------------------------- Table 1 and Fig. 2
    say("Table 1")
    traj = sample(prog, model.joint_names, "nominal")
    tun = tuning_result(model, traj, dyn, "paper", worst_case=True)
    H(2, "Table 1: effective inertias and PD gains")
    P(f"J_eff,k = J_mk + d_kk / r_k^2 (eq. 4) along the motion, K_P = J_eff,max omega_r^2 / 4 (eq. 8), "
      f"K_D = 2 sqrt(K_P J_eff,max) (eq. 7), omega_r = {wr:g} rad/s. Paper's values in brackets.")
    rows = []
    for k, j in enumerate(tun["joints"], 1):
        p = j.get("paper")
        br = (lambda v, f: f" [{format(v, f)}]") if p else (lambda v, f: "")
        rows.append([str(k), j["name"], f"{j['jeff_max']:.5g}{br(p and p['jeff_max'], '.5g')}",
                     f"{100 * j['variation']:.2f}{br(p and 100 * p['variation'], '.2f')}",
                     f"1/({j['jeff_max']:.5g} s^2)", f"{j['kp']:.3g}{br(p and p['kp'], '.3g')}",
                     f"{j['kd']:.4g}{br(p and p['kd'], '.4g')}"])
    T(["k", "joint", "J_eff,max [kg m^2]", "variation [%]", "actuator TF", "K_P", "K_D"], rows)
    if "whole_range" in tun["joints"][0]:
        P("Over the whole joint range (dense sampling and IPOPT), J_eff lies in: " + "; ".join(
            f"{j['name']} [{j['whole_range']['jeff_min']:.5g}, {j['whole_range']['jeff_max']:.5g}]"
            for j in tun["joints"]) + ".")
    if any(j.get("paper") for j in tun["joints"]):
        dev = max(abs(j["jeff_max"] / j["paper"]["jeff_max"] - 1) for j in tun["joints"] if j.get("paper"))
        P(f"J_eff,max matches the paper within {100 * dev:.3f} % on every joint (the mass properties are fitted "
          f"to it: `sdt-gen calibrate`). The variations do not match and are not forced: the paper's link "
          f"geometry is unpublished, and on a rigid chain the last joint's d_44 is constant (0 %).")
    H(2, "Fig. 2: the commanded motion")
    for sc in SCENARIOS:
        tr = sample(prog, model.joint_names, sc)
        F(f"fig2_{sc}", plot_trajectory(tr), f"Joint trajectories, scenario `{sc}` ({SCENARIOS[sc].description}); "
          f"{tr.duration:.1f} s at {1000 * tr.period:g} ms.")
    P("Reading of the paper's 'velocities x20' and 'accelerations x50': the motion program's velocity (or "
      "acceleration and jerk) limits are scaled and its end points kept; the moves then become limited by the "
      "other bound, so peak speeds rise less than 20 times.")

    # --------------------------------------------------------------- Figs. 5-9 (LTI)
    H(2, "Figs. 5-9: PD against computed torque on the paper's LTI models")
    P("Plant: eq. (5) per joint, J_eff qdd_m = tau_m - T_L, at J_eff,max (and at J_eff,min for Fig. 6); load "
      "T^_L of eq. (3) from the generated functions at the reference, computed every interpolation period and "
      "held. PD continuous on the planner's samples interpolated linearly. Computed torque (CTC): the same PD "
      "plus the feedforward of T^_L, while the plant sees T^_L (1 + A sin(omega_D t)). For each scenario "
      "J_eff,max and the gains are recomputed from its motion, as the paper does for Figs. 8 and 9. Past the "
      "paper, 'CTC (inverse dynamics)' feeds forward T^_L + J_eff(q_r) r qdd_r, the whole of eq. (2).")
    lti = {}
    for sc in SCENARIOS:
        say(f"LTI {sc}")
        lti[sc] = run_scenario(model, dyn, prog, sc, plant="lti")
    fnd = findings(lti)
    for sc, res in lti.items():
        s = SCENARIOS[sc]
        H(3, f"Scenario `{sc}` ({PAPER_FIGS[sc]}: A = {s.A:g} [{s.A:g}], omega_D = {s.omega_d:g} "
             f"[{s.omega_d:g}] rad/s)")
        T(["run"] + [f"max abs e {n}" for n in names] + [f"rms e {n}" for n in names],
          [[lab] + _mrad(res.runs[key].max_abs_error) + _mrad(res.runs[key].rms_error)
           for key, lab in (("pd", "PD, J_eff,max"), ("pd_jmin", "PD, J_eff,min"), ("ctc", "CTC (T^_L)"),
                            ("ctc_full", "CTC (inverse dynamics)"))])
        T(["gains"] + names, [["K_P"] + [_fmt(v, 4) for v in res.kp], ["K_D"] + [_fmt(v, 4) for v in res.kd],
                              ["J_eff,max"] + [_fmt(t.jeff_max, 6) for t in res.tuning]])
        if sc == "nominal":
            F("fig5", plot_tracking(res, "pd", "Fig. 5: position tracking with PD, LTI plant at J_eff,max"),
              "Fig. 5: reference (blue) and actual (red) positions under PD, LTI plant at J_eff,max.")
            F("fig6", plot_errors(res, [("pd", "J_eff,max", "tab:blue"), ("pd_jmin", "J_eff,min", "tab:red")],
                                  "Fig. 6: errors with PD, LTI plant at J_eff,max (blue) and J_eff,min (red)"),
              "Fig. 6: errors with PD at the largest and smallest effective inertia.")
        F(f"fig_{sc}", plot_errors(res, [("pd", "PD", "tab:blue"), ("ctc", "CTC", "tab:red")],
                                   f"{PAPER_FIGS[sc]}: errors, CTC (red) and PD (blue), A = {s.A:g}, "
                                   f"omega_D = {s.omega_d:g}, scenario {sc}"),
          f"{PAPER_FIGS[sc]}: errors under CTC (red) and PD (blue), scenario `{sc}`.")
        f = fnd[sc]
        P(f"The paper: {PAPER_SAYS[sc]}. Ours: PD / CTC max-error ratio "
          + ", ".join(f"{n} {r:.3f}" for n, r in zip(names, f["ratio_max"]))
          + "; rms ratio " + ", ".join(f"{n} {r:.3f}" for n, r in zip(names, f["ratio_rms"]))
          + "; CTC's error is the larger in " + ", ".join(f"{100 * w:.0f} %" for w in f["ctc_worse_share"])
          + " of the periods; the inverse-dynamics feedforward cuts CTC's max error by "
          + ", ".join(f"{r:.0f}x" for r in f["full_ratio_max"]) + "." + _torque_sentence(res, model))
    H(3, "Findings")
    nom, vel, acc = fnd["nominal"], fnd["vel_x20"], fnd["acc_x50"]
    dev = max(abs(r - 1) for r in nom["ratio_max"])
    ok = dev < 0.10 and min(nom["ctc_worse_share"]) > 0
    P(f"**Slow motion (nominal): {'reproduced' if ok else 'not reproduced'}.** CTC's max error is within "
      f"{100 * dev:.1f} % of PD's on every joint, and CTC is the worse of the two in "
      f"{100 * min(nom['ctc_worse_share']):.0f} to {100 * max(nom['ctc_worse_share']):.0f} % of the periods (the "
      f"paper: no better, in some segments slightly worse, from the 5 % load error).")
    speed = (np.abs(lti["vel_x20"].traj.qd).max(axis=0) / np.abs(lti["nominal"].traj.qd).max(axis=0))
    grows = all(v > n for v, n in zip(vel["ratio_max"], nom["ratio_max"]))
    strong = min(vel["ratio_max"]) > 2
    verdict = "reproduced" if grows and strong else ("reproduced in direction, smaller in size" if grows
                                                     else "not reproduced")
    P(f"**Velocities x20: {verdict}.** CTC's max error is {min(vel['ratio_max']):.2f} to "
      f"{max(vel['ratio_max']):.2f} times smaller than PD's (against {min(nom['ratio_max']):.2f} to "
      f"{max(nom['ratio_max']):.2f} on the slow motion). With the limits scaled, peak joint speeds rise "
      f"{speed.min():.1f} to {speed.max():.1f} times, not 20 (the moves become acceleration-bound), and the "
      f"velocity torques in T^_L with them.")
    gain = min(acc["ratio_max"]) > 1.3
    P(f"**Accelerations x50: {'reproduced' if gain else 'not reproduced'}.** PD / CTC = "
      f"{min(acc['ratio_max']):.3f} to {max(acc['ratio_max']):.3f}. The error left to both controllers is "
      f"J_eff qdd_r / K_P, the joint's own inertia, which the paper's feedforward T^_L leaves out by "
      f"construction (eq. 3 subtracts d_kk qdd_k); feeding it forward too cuts the error "
      f"{min(acc['full_ratio_max']):.0f} to {max(acc['full_ratio_max']):.0f} times."
      + ("" if gain else " The paper's gain on this motion needs coupling torques (d_jk qdd_j, j != k) "
         "comparable to J_eff qdd, which this model's chain, with balanced gimbals, does not have."))

    # --------------------------------------------------------------- past the paper
    H(2, "Past the paper: the nonlinear plant")
    P("Plant: the coupled 4-DoF chain from the generated forward dynamics with the rotors reflected, "
      "(s D + diag(J_m r^2)) qdd + s (h + g) + diag(B r^2) qd = r (tau_m - A sin(omega_D t) T^_L), with the "
      "link masses and inertias times s (model mismatch; the controller keeps s = 1). The generated C "
      "controller runs once per interpolation period and its torque is held; it saturates at the rated "
      "torques. Both controllers face the same plant.")
    nl = {}
    for sc in SCENARIOS:
        say(f"nonlinear {sc}")
        nl[sc] = run_scenario(model, dyn, prog, sc, plant="nonlinear")
    rows = [row for sc, res in nl.items() for row in _error_rows([sc], res, label=RUN_LABELS.get)]
    T(["scenario", "run"] + [f"max abs e {n}" for n in names] + ["saturated periods", "settles"], rows)
    diff = float(np.max(np.abs(nl["nominal"].runs["pd"].max_abs_error / lti["nominal"].runs["pd"].max_abs_error - 1)))
    lti_over = [sc for sc, res in lti.items() if any(not x["saturated"] for x in torque_exceedances(res, model))]
    nl_sat = [sc for sc, res in nl.items() if any(np.count_nonzero(r.saturation) for r in res.runs.values())]
    failing = [f"`{sc}` ({'; '.join(lost)})" for sc, lost in ((sc, _not_holding(res, model)) for sc, res in nl.items())
               if lost]
    P(f"On the nominal motion the nonlinear plant's PD errors are within {100 * diff:.1f} % of the LTI model's "
      f"at J_eff,max" + (": the per-joint model is good for the slow motion. " if diff < 0.15 else ". ")
      + (f"On the LTI model the {', '.join(f'`{sc}`' for sc in lti_over)} motion(s) ask more motor torque than "
         f"rated; " if lti_over else "No LTI run asks more motor torque than rated; ")
      + (f"on the nonlinear plant the drives saturate in {', '.join(f'`{sc}`' for sc in nl_sat)} (see the "
         f"saturated periods). " if nl_sat else "the nonlinear plant's drives never saturate. ")
      + (f"After the reference stops, held {HOLD_SECONDS:g} s, every run settles within {END_TOLERANCE:g} rad "
         f"of its target." if not failing else
         f"Runs that do not settle within {END_TOLERANCE:g} rad of the target {HOLD_SECONDS:g} s after the "
         f"reference stops: " + "; ".join(failing) + "."))
    for sc in ("nominal", "vel_x20"):
        res = nl[sc]
        F(f"nl_{sc}", plot_errors(res, [("pd", "PD", "tab:blue"), ("ctc", "CTC", "tab:red"),
                                        ("ctc_full", "CTC (inverse dynamics)", "tab:green")],
                                  f"Nonlinear plant, discrete controller, saturation: scenario {sc}"),
          f"Errors on the nonlinear plant, scenario `{sc}`.")

    H(3, "Model mismatch: link masses and inertias +/-10 %")
    scaled = {(s_, sc): run_scenario(model, dyn, prog, sc, plant="nonlinear", mass_scale=s_)
              for s_ in (0.9, 1.1) for sc in ("nominal", "vel_x20")}
    T(["mass scale", "scenario", "run"] + [f"max abs e {n}" for n in names] + ["saturated periods", "settles"],
      [row for (s_, sc), res in scaled.items() for row in _error_rows([f"{s_:g}", sc], res)])
    heavy = [(res, key) for (s_, sc), res in scaled.items() if s_ == 1.1
             for key in ("pd", "ctc", "ctc_full") if np.count_nonzero(res.runs[key].saturation)]
    def _heavy_sentence(res, key) -> str:
        lost = _not_holding(res, model)
        head = (f"; at mass scale 1.1 the `{res.name}` motion saturates the drives in "
                f"{np.count_nonzero(res.runs[key].saturation)} of {len(res.traj.t) - 1} periods")
        if lost:
            return (head + ", and the loop does not hold the motion: " + "; ".join(lost) + ". "
                    + ("None of the control laws holds it: the drive is too weak for the heavier plant on this "
                       "motion, and the error is bounded neither by the control law nor by the ratings."
                       if len(lost) == len(res.runs) else "Where a run does settle it is the control law that "
                                                          "makes the difference."))
        return (head + "; while saturated the error is set by the motor ratings, not by the control law, and every "
                f"run settles within {END_TOLERANCE:g} rad {HOLD_SECONDS:g} s after the reference stops.")

    P("With the plant's masses off by 10 %, the feedforward is off by about as much and CTC's advantage shrinks"
      + (_heavy_sentence(*heavy[0]) if heavy else "."))

    H(3, "Model mismatch: a heavier pilot, seated off the axis")
    last = model.joints[-1].name
    payload, offset = 25.0, (0.0, 0.10, 0.0)
    heavy_model = with_payload(model, last, payload, offset)
    say(f"payload model {heavy_model.name}")
    heavy_dyn = dynamics_for(heavy_model)
    T(["scenario", "run"] + [f"max abs e {n}" for n in names] + ["saturated periods", "settles"],
      [row for sc in ("nominal", "vel_x20")
       for row in _error_rows([sc], run_scenario(model, dyn, prog, sc, plant="nonlinear", plant_dynamics=heavy_dyn))])
    grav = payload * float(np.linalg.norm(model.gravity)) * float(np.hypot(offset[0], offset[1]))
    static = grav / (lti["nominal"].kp[-1] * model.joints[-1].actuator.gear_ratio)
    P(f"The plant carries {payload:g} kg more on `{last}`, {100 * np.hypot(offset[0], offset[1]):g} cm from its "
      f"axis (`sdt_sym.model.robot.with_payload`, a second generated model; `sdt-gen simulate --plant-model FILE` takes "
      f"any model file with the same joints); the controller and its T^_L keep the nominal model. The payload's "
      f"gravity, up to {grav:.0f} N m on `{last}`, is a static load that no feedforward from the nominal model "
      f"removes: PD answers it with an error of about {1e3 * static:.3f} mrad (T / (K_P r)).")

    H(3, "Encoder quantisation")
    rows, quant = [], {}
    for bits in (0, 16, 20, 23):          # 0: exact readings, the nominal nonlinear run above
        res = nl["nominal"] if bits == 0 else run_scenario(model, dyn, prog, "nominal", plant="nonlinear",
                                                           counts_per_rev=2.0**bits)
        quant[bits] = res
        for key in ("pd", "ctc"):
            run = res.runs[key]
            rows.append([f"2^{bits}" if bits else "exact", key] + _mrad(run.max_abs_error)
                        + [_fmt(float(np.max(np.abs(run.tau_motor[:, k]))), 4) for k in range(model.n)]
                        + [str(int(np.count_nonzero(run.saturation)))])
    T(["counts/rev", "run"] + [f"max abs e {n}" for n in names] + [f"max abs tau {n} [N m]" for n in names]
      + ["saturated periods"], rows)
    r_min = min(j.actuator.gear_ratio for j in model.joints)
    lsb = 2 * np.pi / 2**16 / r_min
    kd_max = max(quant[0].kd[k] for k in range(model.n) if model.joints[k].actuator.gear_ratio == r_min)
    fine = [b for b in (16, 20, 23) if np.all(quant[b].runs["pd"].max_abs_error
                                              <= 1.1 * quant[0].runs["pd"].max_abs_error)]
    P(f"The discrete controller differentiates the encoder reading over one period. At gear ratio {r_min:g} one "
      f"count of a 16-bit encoder is {1e6 * lsb:.0f} urad, a velocity step of {lsb / traj.period:.3f} rad/s, "
      f"which K_D = {kd_max:.4g} turns into {kd_max * lsb / traj.period:.4g} N m of torque noise"
      + (f". From 2^{fine[0]} counts per revolution on, the errors stay within 10 % of exact readings."
         if fine else "; none of the resolutions tried keeps the errors within 10 % of exact readings."))

    # --------------------------------------------------------------- structural mode
    H(2, "Past the paper: a structural mode at omega_r and the rule omega_n <= omega_r / 2")
    say("structural mode")
    study = structural_study(model, dyn, prog)
    P(f"Each joint of the LTI plant as a two-mass drive: half of J_eff,max on the sensed drive side, half "
      f"behind a spring-damper whose frequency with the drive locked is omega_r = {wr:g} rad/s (as a CAD modal "
      f"analysis gives it), damping ratio 0.02. PD on the drive side with K_P = J_eff,max omega_n^2, K_D from "
      f"eq. (7). Least damping of the closed-loop poles from python-control on the same model; the step is a "
      f"1 mrad reference step from rest; errors are the load side's along the nominal motion.")
    T(["omega_n / omega_r", "least damping", "step overshoot [%]", "2 % settling [s]",
       f"max abs e {names[-1]} [mrad]", "same, rigid plant [mrad]"],
      [[f"{r['ratio']:g}" + (" (rule)" if r["ratio"] == 0.5 else ""), f"{min(r['min_damping']):.3f}",
        f"{100 * max(0.0, max(r['step_overshoot'])):.1f}", f"{max(r['settling_time']):.3f}",
        f"{1e3 * r['max_abs_error'][-1]:.4f}", f"{1e3 * r['rigid_max_abs_error'][-1]:.4f}"] for r in study])
    rule = next(r for r in study if r["ratio"] == 0.5)
    worst = study[-1]
    best = min(rule["min_damping"]) >= max(min(r["min_damping"]) for r in study)
    P(f"At the rule's limit (omega_n = omega_r / 2) the least damping is {min(rule['min_damping']):.3f}"
      f"{' (the best of the ratios studied)' if best else ''}, the step settles in "
      f"{max(rule['settling_time']):.3f} s with {100 * max(0.0, max(rule['step_overshoot'])):.1f} % overshoot. "
      f"Breaking the rule, the damping falls to {min(worst['min_damping']):.3f} at omega_n = "
      f"{worst['ratio']:g} omega_r, the load overshoots by {100 * max(worst['step_overshoot']):.0f} % and rings "
      f"for {max(worst['settling_time']):.2f} s: the higher gain buys a smaller tracking error on the rigid model "
      f"that the flexible structure does not deliver.")
    F("structural", plot_structural(study, model.n - 1, names[-1]),
      "Load-side step responses with a structural mode at omega_r, per omega_n / omega_r.")

    # --------------------------------------------------------------- engine speed
    H(2, "Simulation engine")
    secs = [r.seconds for res in nl.values() for r in res.runs.values()]
    simulated = [res.traj.duration for res in nl.values() for _ in res.runs]
    factors = np.array(simulated) / np.array(secs)
    P(f"The closed loop runs in generated C (`{model.name}_sim.c`: the generated controller, the generated plant, "
      f"RK4), one call per motion. Nonlinear runs in this report: median {np.median(factors):.0f}x real time "
      f"(range {factors.min():.0f} to {factors.max():.0f}x) at {1000 * traj.period:g} ms, one RK4 step per "
      f"period. `python -m benchmarks.simulate` measures it against the plain Python reference loop.")
    fine = run_scenario(model, dyn, prog, "nominal", plant="nonlinear", substeps=8)
    drift = max(float(np.max(np.abs(fine.runs[k].error - nl["nominal"].runs[k].error))) for k in fine.runs)
    P(f"Integration error: with 8 RK4 steps per period instead of 1, the nominal nonlinear errors change by at "
      f"most {drift:.1e} rad, against errors of {1e3 * float(np.min(nl['nominal'].runs['pd'].max_abs_error)):.2f} "
      f"mrad and more.")
    P(f"Report computed in {time.perf_counter() - t_start:.1f} s.")
    data = {"tuning": tun, "findings": fnd, "structural": [
        {k: v for k, v in r.items() if k not in ("step_t", "step_load")} for r in study]}
    return B, figs, data


def _md(blocks, figdir: str) -> str:
    out = []
    for b in blocks:
        if b[0] == "h":
            out.append("#" * b[1] + " " + b[2])
        elif b[0] == "p":
            out.append(b[1])
        elif b[0] == "table":
            head, rows = b[1], b[2]
            out.append("| " + " | ".join(head) + " |\n|" + "---|" * len(head) + "\n"
                       + "\n".join("| " + " | ".join(r) + " |" for r in rows))
        elif b[0] == "img":
            out.append(f"![{b[2]}]({figdir}/{b[1]}.png)\n\n*{b[2]}*")
    return "\n\n".join(out) + "\n"


def _inline(text: str) -> str:
    """The Markdown this report uses inline (**bold**, `code`), as HTML."""
    import re

    t = html.escape(text, quote=False)
    t = re.sub(r"\*\*(.+?)\*\*", r"<strong>\1</strong>", t)
    return re.sub(r"`(.+?)`", r"<code>\1</code>", t)


def _html(blocks, figs: dict[str, bytes], title: str) -> str:
    out = [f"<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>{html.escape(title)}</title>",
           "<style>body{font-family:sans-serif;max-width:1100px;margin:2em auto;line-height:1.45}"
           "table{border-collapse:collapse;margin:1em 0;font-size:90%}td,th{border:1px solid #bbb;"
           "padding:3px 7px;text-align:right}th{background:#eee}img{max-width:100%}"
           "figcaption{font-style:italic;margin-bottom:1.5em}</style></head><body>"]
    for b in blocks:
        if b[0] == "h":
            out.append(f"<h{b[1]}>{_inline(b[2])}</h{b[1]}>")
        elif b[0] == "p":
            out.append(f"<p>{_inline(b[1])}</p>")
        elif b[0] == "table":
            out.append("<table><tr>" + "".join(f"<th>{_inline(h)}</th>" for h in b[1]) + "</tr>"
                       + "".join("<tr>" + "".join(f"<td>{_inline(c)}</td>" for c in r) + "</tr>" for r in b[2])
                       + "</table>")
        elif b[0] == "img":
            data = base64.b64encode(figs[b[1]]).decode("ascii")
            out.append(f"<figure><img alt=\"{html.escape(b[2])}\" src=\"data:image/png;base64,{data}\">"
                       f"<figcaption>{_inline(b[2])}</figcaption></figure>")
    out.append("</body></html>")
    return "\n".join(out) + "\n"


def write_report(model, motion: str, out: Path, log=None, force: bool = False) -> list[Path]:
    """Compute the report, then write ``report.md``, ``report.html``, ``report.json`` and
    ``figures/*.png`` into ``out`` (each file whole; nothing is written before all is computed).

    ``out`` is a new folder or one ``sdt-gen`` wrote results into before: a file there
    that it did not write (its record, :data:`sdt_sym.files.RECORD`) or that
    changed since is overwritten only with ``force``; that is checked before the
    report is computed and again, for every file, before anything is written.
    Raises :class:`sdt_sym.files.FolderError` (a ValueError) otherwise.
    """
    import json

    names = ["report.md", "report.html", "report.json"]
    check_result_folder(out, names, force, "sdt-gen report")
    blocks, figs, data = build_report(model, motion, log=log)
    out = Path(out)
    title = blocks[0][2]
    files: dict[str, bytes | str] = {f"figures/{key}.png": png for key, png in figs.items()}
    files["report.md"] = _md(blocks, "figures")
    files["report.html"] = _html(blocks, figs, title)
    files["report.json"] = json.dumps(data, indent=2, default=float) + "\n"
    written = write_result_folder(out, files, force, "sdt-gen report")
    return [p for p in written if p.name in names]
