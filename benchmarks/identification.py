"""Identification of the SDT from its own simulated closed loop.

    python -m benchmarks.identification     # writes benchmarks/identification_results.md

The pipeline is ``tests/sdt_identification.py`` (the slow test runs the same): a hidden
"true" SDT (other masses and inertias, a heavier pilot off the gimbal centre) is the
nonlinear plant of the design's generated controller (Table 1 gains, PD + T^_L, 1 kHz,
2^20-count motor encoders, saturation), driven along the excitation ``sdt-gen excite --duration 60`` makes; the log holds
the encoder readings and the motor torques with white noise of 1 % of each rating; the
bundled model file and the log are all ``identify`` sees.  Printed and written:

* per base parameter the true value, the OLS and WLS estimates with their standard
  deviations, the consistent fit, and the WLS error in standard deviations; over
  ``SEEDS`` noise draws the RMS of those errors in standard deviations (1 when the
  standard deviations are right);
* the held-out torque prediction error against the injected noise, both as the fit sees
  them (through the same zero-phase filter and decimation), and the true parameters' error
  on the same rows (what the signal processing alone leaves);
* whether every identified model is physically consistent;
* J_eff,max, its variation and the Table 1 gains (eqs. 4, 7, 8 along the typical motion)
  from the design, the truth and the identified model, beside the paper's Table 1;
* the paper's PD and CTC runs (LTI plant) rerun on the identified model and on the truth,
  and the nonlinear plant of the truth driven by the identified model's controller and by
  the design's;
* the same identification through the command line (``sdt-gen identify`` on the log as CSV).
"""
from __future__ import annotations

import contextlib
import io
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from sdt_sym.cli import main as cli_main
from sdt_sym.control.closedloop import run_scenario
from sdt_sym.control.generated import dynamics_for
from sdt_sym.control.identify import consistency_problems, log_csv, parameter_unit, prepare
from sdt_sym.control.tuning import tune
from sdt_sym.files import atomic_write
from sdt_sym.model.motion import load_motion, sample
from sdt_sym.model.robot import load_model, resolve_model_path
from sdt_sym.paper.data import TABLE1

from .harness import machine

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "tests"))
import sdt_identification as proof  # noqa: E402  (the pipeline the slow test shares)

SEEDS = 5


def _table1(model, dyn, typical):
    rows = tune(dyn.effective_inertia(typical.q), typical.t, model.joint_names, model.lowest_natural_frequency)
    return rows


def main() -> int:
    ex, _ = proof.excitation(load_model("sdt"), dynamics_for(load_model("sdt")))
    t0 = time.perf_counter()
    runs = [proof.run_proof(seed=s) for s in range(SEEDS)]
    seconds = (time.perf_counter() - t0) / SEEDS
    p = runs[0]
    ident, model, truth = p.ident, p.model, p.truth
    names = ident.base.names
    z = np.array([(r.ident.wls - r.beta_true) / r.ident.wls_std for r in runs])       # (seeds, base)
    z_rms = np.sqrt(np.mean(z ** 2, axis=0))
    out = ["# Identification of the SDT from its own closed loop", "",
           f"Machine: {machine()} (shared with other work while it ran: times are indicative).", "",
           "Command: `python -m benchmarks.identification`. Pipeline: `tests/sdt_identification.py` (module "
           "docstring). The truth: masses x" + ", ".join(f"{v:g} ({k})" for k, v in proof.TRUTH['mass'].items())
           + "; inertias about the centres of mass x" + ", ".join(f"{v:g} ({k})" for k, v in
                                                                   proof.TRUTH['inertia'].items())
           + f"; a {proof.PAYLOAD:g} kg pilot offset at {proof.PAYLOAD_AT} m in the cabin's frame. Log: "
           f"{len(p.log.t)} rows at {p.log.period * 1e3:g} ms (`sdt-gen excite --duration {proof.DURATION:g}`: "
           f"condition number {ex.cond:.3g}, IPOPT {ex.status}), 2^20-count motor encoders, motor-torque noise "
           f"{100 * proof.NOISE_SHARE:g} % of each rating (" + ", ".join(
               f"{s:g} N m" for s in p.noise) + f", motor side). Filter cut-off {ident.cutoff:g} Hz, decimation by "
           f"{ident.decimation}, {ident.fit_rows} fitted and {ident.holdout_rows} held-out rows (the last 20 %). "
           f"Closed loop: max |e| " + ", ".join(f"{e:.3g}" for e in p.run.max_abs_error)
           + f" rad, saturated in {int(np.count_nonzero(p.run.saturation))} of {len(p.run.saturation)} periods. "
           f"Per noise draw (two closed loops, filter, fits): {seconds:.1f} s.", "",
           "## Base parameters (seed 0; motor side, the generated base regressor's)", "",
           "| base parameter | unit | true | OLS | std | WLS | std | consistent | (WLS - true) / std | "
           f"RMS of that over {SEEDS} seeds |", "|---|---|---|---|---|---|---|---|---|---|"]
    for i, nm in enumerate(names):
        out.append(f"| `{nm}` | {parameter_unit(nm)} | {p.beta_true[i]:.6g} | {ident.ols[i]:.6g} | {ident.ols_std[i]:.3g} | "
                   f"{ident.wls[i]:.6g} | {ident.wls_std[i]:.3g} | {ident.physical[i]:.6g} | {z[0, i]:+.2f} | "
                   f"{z_rms[i]:.2f} |")
    out += ["", f"Over all {SEEDS} seeds and {len(names)} base parameters: RMS of (WLS - true) / std = "
            f"{np.sqrt(np.mean(z ** 2)):.2f}, largest |.| = {np.max(np.abs(z)):.2f}.", "",
            "Groupings: " + "; ".join(g for g in ident.base.groupings if " + " in g or " - " in g), "",
            "## Held-out torque prediction against the injected noise (motor side, N m RMS)", "",
            "Both through the fit's zero-phase filter and decimation, on the held-out rows; the ratio is the "
            "consistent fit's error over the filtered injected noise (the goal: within 1.2).", "",
            "| joint | injected std (raw) | injected, as the fit sees it | OLS | WLS | consistent | true parameters | "
            "ratio (seed 0) | worst ratio over seeds |", "|---|---|---|---|---|---|---|---|---|"]
    ratios = np.array([r.ident.holdout_rms["physical"] / r.filtered_noise_rms for r in runs])
    for k, jn in enumerate(model.joint_names):
        out.append(f"| {jn} | {p.noise[k]:.4g} | {p.filtered_noise_rms[k]:.4g} | {ident.holdout_rms['ols'][k]:.4g} | "
                   f"{ident.holdout_rms['wls'][k]:.4g} | {ident.holdout_rms['physical'][k]:.4g} | "
                   f"{p.true_holdout_rms[k]:.4g} | {ratios[0, k]:.3f} | {ratios[:, k].max():.3f} |")
    # the same without the torque's filter: the logged torque at the held-out rows minus the consistent fit's
    # prediction at the filtered states; the drives' own torque ripple from the quantised encoders is in it
    idx, q, qd, qdd, _, _ = prepare(p.log, ident.cutoff)
    hold = slice(ident.fit_rows, ident.fit_rows + ident.holdout_rows)
    pred = np.asarray(dynamics_for(model).base_regressor(q[hold], qd[hold], qdd[hold])) @ ident.physical
    raw = np.sqrt(np.mean((p.log.tau[idx][hold] - pred) ** 2, axis=0))
    clean_ripple = np.sqrt(np.mean((p.clean.tau[idx][hold] - pred) ** 2, axis=0))
    out += ["", "Without the filter on the torque (the logged torque at the held-out rows minus the consistent fit's "
            "prediction at the filtered states), RMS per joint: " + ", ".join(
                f"{jn} {x:.4g} N m" for jn, x in zip(model.joint_names, raw)) + " against the raw noise "
            + ", ".join(f"{x:.4g}" for x in p.noise) + " N m: the rest is the torque ripple the PD loop makes from "
            "the quantised encoders (backward-difference rates), a real torque above the filter's band that the "
            "positions do not resolve; the fit therefore compares both sides in the filter's band. (The "
            "same residual of the noise-free log: " + ", ".join(f"{x:.4g}" for x in clean_ripple) + " N m.)"]
    bad = [(s, consistency_problems(r.ident.identified_model())) for s, r in enumerate(runs)]
    out += ["", "Physically consistent (mass > 0, inertia about the centre of mass positive definite, triangle "
            "inequalities): " + ("every identified model, all seeds." if not any(b for _, b in bad) else
                                 "NO: " + "; ".join(f"seed {s}: {b}" for s, b in bad if b)), ""]
    # Table 1 from the design, the truth and the identified model
    typical = sample(load_motion("typical", model.joint_names), model.joint_names)
    ident_model = ident.identified_model()
    dyn = dynamics_for(model)
    dyn_truth, dyn_id = dynamics_for(truth), dynamics_for(ident_model)
    t_design, t_truth, t_id = (_table1(m, d, typical) for m, d in ((model, dyn), (truth, dyn_truth),
                                                                   (ident_model, dyn_id)))
    out += ["## J_eff,max and the Table 1 gains along the typical motion", "",
            "J_eff,max [kg m^2, motor side], variation (J_max - J_min) / J_max, K_P [N m/rad], K_D [N m s/rad] "
            "(eqs. 4, 7, 8).", "",
            "| joint | quantity | paper (Table 1) | design (bundled model) | truth | identified | identified / truth - 1 |",
            "|---|---|---|---|---|---|---|"]
    for k, jn in enumerate(model.joint_names):
        for label, attr, paper in (("J_eff,max", "jeff_max", TABLE1[k]["jeff_max"]),
                                   ("variation [%]", None, TABLE1[k]["variation"]),
                                   ("K_P", "kp", TABLE1[k]["kp"]), ("K_D", "kd", TABLE1[k]["kd"])):
            def val(rows):
                r = rows[k]
                return 100 * (r.jeff_max - r.jeff_min) / r.jeff_max if attr is None else getattr(r, attr)
            a, b, c = val(t_design), val(t_truth), val(t_id)
            rel = f"{c / b - 1:+.2e}" if b else f"{c - b:+.2e} (difference)"
            out.append(f"| {jn} | {label} | {paper:.5g} | {a:.5g} | {b:.5g} | {c:.5g} | {rel} |")
    # PD against CTC on the identified model, the truth, and the truth's plant under the identified controller
    program = load_motion("typical", model.joint_names)
    out += ["", "## PD against CTC rerun on the identified model", "",
            "Max |e| per joint [rad] on the nominal scenario. LTI: the paper's plant (5) at each model's own "
            "J_eff,max with its T^_L. Nonlinear: the truth's chain as the plant (saturation at the ratings), "
            "driven by the controller and gains of the model in the column.", "",
            "| plant | run | " + " | ".join(f"{jn}: truth / identified / design" for jn in model.joint_names) + " |",
            "|---|---|" + "---|" * model.n]
    lti = {nm: run_scenario(m, d, program, "nominal", plant="lti")
           for nm, (m, d) in (("truth", (truth, dyn_truth)), ("identified", (ident_model, dyn_id)),
                              ("design", (model, dyn)))}
    nl = {nm: run_scenario(m, d, program, "nominal", plant="nonlinear", plant_model=dyn_truth)
          for nm, (m, d) in (("identified", (ident_model, dyn_id)), ("design", (model, dyn)))}
    nl["truth"] = run_scenario(truth, dyn_truth, program, "nominal", plant="nonlinear")
    for plant, res, keys in (("LTI", lti, ("pd", "pd_jmin", "ctc", "ctc_full")), ("nonlinear", nl,
                                                                                  ("pd", "ctc", "ctc_full"))):
        for key in keys:
            cells = [" / ".join(f"{res[nm].runs[key].max_abs_error[k]:.3g}" for nm in ("truth", "identified", "design"))
                     for k in range(model.n)]
            out.append(f"| {plant} | {key} | " + " | ".join(cells) + " |")
    # the command line on the log as a file
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        data = tmp / "sdt_log.csv"
        data.write_text(log_csv(p.log, model, ["the SDT's simulated closed loop (benchmarks/identification.py)"]))
        src = tmp / "sdt.toml"
        src.write_bytes(resolve_model_path("sdt")[0].read_bytes())
        buf = io.StringIO()
        t1 = time.perf_counter()
        with contextlib.redirect_stdout(buf):
            code = cli_main(["identify", "--model", str(src), "--data", str(data), "--out", str(tmp / "sdt_id.toml"),
                             "-q"])
        cli_seconds = time.perf_counter() - t1
        via_cli = load_model(str(tmp / "sdt_id.toml")) if code == 0 else None
        size = data.stat().st_size
    same = via_cli is not None and all(
        abs(a.link.mass - b.link.mass) <= 1e-6 * b.link.mass for a, b in zip(via_cli.joints, ident_model.joints))
    out += ["", "## The command line", "",
            f"`sdt-gen identify --model sdt.toml --data sdt_log.csv --out sdt_id.toml` on the seed-0 log written as CSV "
            f"({size / 1e6:.1f} MB): exit {code}, {cli_seconds:.1f} s (reading the CSV, filter, fits, writing); the "
            f"written masses {'equal' if same else 'DIFFER FROM'} the in-process fit's to 1e-6.", ""]
    text = "\n".join(out)
    print(text)
    atomic_write(HERE / "identification_results.md", text)
    return 0 if code == 0 and not any(b for _, b in bad) else 1


if __name__ == "__main__":
    raise SystemExit(main())
