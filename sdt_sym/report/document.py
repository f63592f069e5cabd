"""`sdt-gen report`: what was computed for a model, in Markdown and in HTML.

Every number in the report is computed in the run that writes it, for any model with
an omega_r: the effective inertias along the motion and the PD gains from them, the
commanded motion, PD against computed torque on per-joint LTI plants and on the
nonlinear chain, model mismatch, encoder quantisation, a structural mode and the
engine's speed.  The report states what was computed and nothing more.

The document is built in two steps: :func:`compute` runs everything into a
:class:`Runs`, then one short function per section writes its blocks.  Those blocks
pass through a :class:`Commentary`, whose default adds nothing; a layer above (the
paper's study, :mod:`sdt_sym.paper.report`) gives its own to rename headings and
figures, extend paragraphs and add sections of comparison with published values.
The document is a list of blocks rendered twice: Markdown (plots as PNG files beside
it) and HTML (plots embedded).
"""
from __future__ import annotations

import base64
import html
import re
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from sdt_sym.version import __version__
from sdt_sym.model.robot import with_payload
from sdt_sym.control.closedloop import END_TOLERANCE, HOLD_SECONDS, RUN_LABELS, run_scenario, structural_study, torque_exceedances, \
    torque_warnings
from sdt_sym.report.plots import plot_errors, plot_structural, plot_tracking, plot_trajectory
from sdt_sym.files import check_result_folder, write_result_folder
from sdt_sym.model.motion import SCENARIOS, load_motion, sample

__all__ = ["Commentary", "Document", "Runs", "build_report", "compute", "cueing_runs", "cueing_section", "findings",
           "literal", "md_literal", "plain", "write_report"]

#: The payload of the model-mismatch section: mass [kg] on the last joint's link, and its offset [m].
PAYLOAD_MASS, PAYLOAD_OFFSET = 25.0, (0.0, 0.10, 0.0)
#: Encoder resolutions of the quantisation section, as bits per revolution (0: exact readings).
ENCODER_BITS = (0, 16, 20, 23)
#: The scenarios the model-mismatch sections run.
MISMATCH_SCENARIOS = ("nominal", "vel_x20")


def findings(lti: dict) -> dict:
    """PD against computed torque as numbers, from LTI results keyed by scenario.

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


# ------------------------------------------------------------------ what is computed

@dataclass
class Runs:
    """Everything the report states, computed once by :func:`compute`."""

    model: object
    dyn: object
    prog: object
    traj: object                      # the nominal scenario's samples
    tuning: dict                      # :func:`sdt_sym.control.tuning.tuning_result`, worst case included
    lti: dict                         # scenario -> ScenarioResult on the LTI plants
    findings: dict                    # :func:`findings` of ``lti``
    nonlinear: dict                   # scenario -> ScenarioResult on the nonlinear plant
    scaled: dict                      # (mass scale, scenario) -> ScenarioResult
    payload: dict                     # scenario -> ScenarioResult with the payload model as plant
    quantised: dict                   # encoder bits -> nominal ScenarioResult (0: ``nonlinear["nominal"]``)
    structural: list                  # :func:`sdt_sym.control.closedloop.structural_study`
    substepped: object                # nominal nonlinear with 8 RK4 steps per period
    started: float = field(default_factory=time.perf_counter)
    cueing: dict | None = None        # :func:`cueing_runs` of a flight, or None (no cueing section)

    @property
    def names(self) -> list[str]:
        return list(self.model.joint_names)


def _load(model, motion: str):
    from sdt_sym.control.generated import dynamics_for

    if model.lowest_natural_frequency is None:
        raise ValueError(f"{model.source}: [structure] lowest_natural_frequency is needed for the report")
    prog = load_motion(motion, model.joint_names, {j.name: j.q_limits for j in model.joints})
    return prog, dynamics_for(model)


def _payload_runs(model, dyn, prog, say) -> dict:
    from sdt_sym.control.generated import dynamics_for

    heavy = with_payload(model, model.joints[-1].name, PAYLOAD_MASS, PAYLOAD_OFFSET)
    say(f"payload model {heavy.name}")
    plant = dynamics_for(heavy)
    return {sc: run_scenario(model, dyn, prog, sc, plant="nonlinear", plant_model=plant)
            for sc in MISMATCH_SCENARIOS}


def _quantised_runs(model, dyn, prog, exact) -> dict:
    return {bits: exact if bits == 0 else run_scenario(model, dyn, prog, "nominal", plant="nonlinear",
                                                       counts_per_rev=2.0**bits) for bits in ENCODER_BITS}


def cueing_runs(model, dyn, flight) -> dict:
    """The motion cueing the report states for ``flight`` (a :class:`sdt_sym.model.flight.Flight`): the
    classical washout (:func:`sdt_sym.control.cueing.washout`), the limits and ratings its trajectory
    exceeds, its perception score against the flight's and its nonlinear closed loop."""
    from sdt_sym.control.cueing import check_trajectory, closed_loop, flight_perception, score, sdt_perception, washout

    res = washout(model, dyn, flight)
    return {"flight": flight, "result": res, "violations": [str(v) for v in check_trajectory(model, dyn, res.traj)],
            "score": score(flight_perception(flight), sdt_perception(model, dyn, res.traj)),
            "loop": closed_loop(model, dyn, res.traj)}


def compute(model, motion: str = "typical", log=None, omega_r_source: str | None = None, flight=None) -> Runs:
    """Run every tuning and simulation the report states (``omega_r_source``: where the model's
    omega_r came from when not from its own file, e.g. an estimate and its basis; ``flight``: a flight
    to cue, for the motion-cueing section)."""
    from sdt_sym.control.tuning import tuning_result

    say = log or (lambda msg: None)
    started = time.perf_counter()
    prog, dyn = _load(model, motion)
    say("tuning")
    traj = sample(prog, model.joint_names, "nominal")
    tun = tuning_result(model, traj, dyn, "paper", worst_case=True)
    if omega_r_source:
        tun["omega_r_source"] = omega_r_source
    lti, nl = {}, {}
    for sc in SCENARIOS:
        say(f"LTI {sc}")
        lti[sc] = run_scenario(model, dyn, prog, sc, plant="lti")
    for sc in SCENARIOS:
        say(f"nonlinear {sc}")
        nl[sc] = run_scenario(model, dyn, prog, sc, plant="nonlinear")
    scaled = {(s, sc): run_scenario(model, dyn, prog, sc, plant="nonlinear", mass_scale=s)
              for s in (0.9, 1.1) for sc in MISMATCH_SCENARIOS}
    payload = _payload_runs(model, dyn, prog, say)
    quant = _quantised_runs(model, dyn, prog, nl["nominal"])
    say("structural mode")
    study = structural_study(model, dyn, prog)
    fine = run_scenario(model, dyn, prog, "nominal", plant="nonlinear", substeps=8)
    cueing = None
    if flight is not None:
        say(f"motion cueing of {flight.name or flight.source}")
        cueing = cueing_runs(model, dyn, flight)
    return Runs(model, dyn, prog, traj, tun, lti, findings(lti), nl, scaled, payload, quant, study, fine, started,
                cueing)


# ------------------------------------------------------------------ the document

@dataclass
class Document:
    """Blocks (``("h", level, text)``, ``("p", text)``, ``("table", head, rows)``,
    ``("img", key, caption)``) and the PNG of every figure by key."""

    blocks: list = field(default_factory=list)
    figs: dict = field(default_factory=dict)

    def h(self, level: int, text: str):
        self.blocks.append(("h", level, text))

    def p(self, text: str):
        self.blocks.append(("p", text))

    def table(self, head: list[str], rows: list[list[str]]):
        self.blocks.append(("table", head, rows))

    def fig(self, key: str, png: bytes, caption: str):
        self.figs[key] = png
        self.blocks.append(("img", key, caption))


class Commentary:
    """What a report says beyond what it computed: by default nothing.

    Every heading and paragraph of a section passes through :meth:`heading` and
    :meth:`paragraph` under a key (``"tuning"``, ``"lti:nominal"``, ...), every
    figure through :meth:`figure`; :meth:`after` may add blocks at the end of each
    section, :meth:`reference` puts published values in brackets beside the computed
    gains, and :meth:`data` adds entries to ``report.json``.
    """

    def start(self, runs: Runs) -> None:
        """Called once with the computed runs, before the first section."""

    def title(self, runs: Runs) -> str:
        return f"{literal(runs.model.title or runs.model.name)}: dynamics, tuning and closed-loop simulation"

    def heading(self, key: str, text: str) -> str:
        return text

    def paragraph(self, key: str, text: str) -> str:
        return text

    def figure(self, key: str, title: str, caption: str) -> tuple[str, str, str]:
        """``(file key, title drawn in the plot, caption)``."""
        return key, title, caption

    def reference(self, joint: str) -> dict | None:
        """Published ``jeff_max``, ``variation`` (fraction), ``kp``, ``kd`` of a joint, or None."""
        return None

    def after(self, section: str, doc: Document, runs: Runs) -> None:
        pass

    def data(self, runs: Runs) -> dict:
        return {}


def _fmt(x: float, digits: int = 4) -> str:
    return f"{x:.{digits}g}"


def _mrad(v) -> list[str]:
    return [f"{1e3 * x:.4f}" for x in v]


def _joined(names, values, fmt: str) -> str:
    return ", ".join(f"{n} {format(v, fmt)}" for n, v in zip(names, values))


def _error_rows(lead: list[str], res, keys=("pd", "ctc", "ctc_full"), label=lambda key: key) -> list[list[str]]:
    """Table rows ``lead + [run] + max |e| per joint + saturated periods + settles`` for runs of one scenario."""
    return [lead + [label(key)] + _mrad(res.runs[key].max_abs_error)
            + [str(int(np.count_nonzero(res.runs[key].saturation))), _settles(res, key)] for key in keys]


def _error_head(names, lead: list[str]) -> list[str]:
    return lead + ["run"] + [f"max abs e {n}" for n in names] + ["saturated periods", "settles"]


def _settles(res, key) -> str:
    """'yes', or how far off the worst joint still is after the hold."""
    c = res.checks[key]
    if c.settled:
        return "yes"
    k = int(np.argmax(c.error_after_hold))
    far = f"{c.error_after_hold[k]:.3g} off after {c.hold_seconds:g} s"
    return f"no: {c.status}" + (f", {far}" if "NOT SETTLED" in c.status else "")


def _torque_sentence(res, model) -> str:
    """What the runs of one scenario ask of the motors against their ratings, in words."""
    over = torque_warnings(res, model, saturated=False)       # the lines `sdt-gen simulate` warns with
    if not over:
        return ""
    return (" These runs ask more motor torque than rated: " + "; ".join(over)
            + ". The LTI plant does not saturate, so its errors here assume torque the motors do not "
              "have; the nonlinear plant below clips at the ratings.")


def _not_holding(res, model, keys=("pd", "ctc", "ctc_full")) -> list[str]:
    """The runs of ``res`` that do not settle after the reference stops, each in words."""
    out = []
    for key in keys:
        c = res.checks[key]
        if c.saturated and all(e <= END_TOLERANCE for e in c.error_after_hold):
            out.append(f"{RUN_LABELS.get(key, key)}: {c.status}; it ends within {END_TOLERANCE:g} of its target, "
                       "but only because the motors were held at their ratings on the way")
        elif not c.settled:
            k = int(np.argmax(c.error_after_hold))
            name, unit = model.joints[k].name, model.joints[k].unit
            out.append(f"{RUN_LABELS.get(key, key)}: {c.status}: `{name}` {c.error_at_stop[k]:.3g} {unit} off its target when "
                       f"the reference stops and {c.error_after_hold[k]:.3g} {unit} off {c.hold_seconds:g} s later")
    return out


class _Writer:
    """The sections' common moves: blocks through the commentary."""

    def __init__(self, doc: Document, runs: Runs, c: Commentary):
        self.doc, self.runs, self.c = doc, runs, c

    def h(self, level: int, key: str, text: str):
        self.doc.h(level, self.c.heading(key, text))

    def p(self, key: str, text: str):
        self.doc.p(self.c.paragraph(key, text))

    def fig(self, key: str, draw, title: str, caption: str):
        """``draw(title) -> png``, called with the commentary's title."""
        key, title, caption = self.c.figure(key, title, caption)
        self.doc.fig(key, draw(title), caption)


# ------------------------------------------------------------------ the sections

def _intro(w: _Writer):
    r = w.runs
    w.doc.h(1, w.c.title(r))
    w.p("intro", f"Model `{r.model.name}` ({r.model.n} DoF: {', '.join(r.names)}), motion {literal(r.prog.name)}, "
                 f"generated with sdt-sym {__version__}. Every number below is computed by this run (`sdt-gen "
                 f"report`). Errors are e = q_r - q in mrad.")


def _tuning_row(k: int, j: dict, ref: dict | None) -> list[str]:
    br = (lambda v, f: f" [{format(v, f)}]") if ref else (lambda v, f: "")
    return [str(k), j["name"], f"{j['jeff_max']:.5g}{br(ref and ref['jeff_max'], '.5g')}",
            f"{100 * j['variation']:.2f}{br(ref and 100 * ref['variation'], '.2f')}",
            f"1/({j['jeff_max']:.5g} s^2)", f"{j['kp']:.3g}{br(ref and ref['kp'], '.3g')}",
            f"{j['kd']:.4g}{br(ref and ref['kd'], '.4g')}"]


def _tuning(w: _Writer):
    tun = w.runs.tuning
    w.h(2, "tuning", "Effective inertias and PD gains")
    w.p("tuning", f"J_eff,k = J_mk + d_kk / r_k^2 along the motion, K_P = J_eff,max omega_r^2 / 4, "
                  f"K_D = 2 sqrt(K_P J_eff,max), omega_r = {tun['omega_r']:g} rad/s"
                  + (f" ({tun['omega_r_source']})." if tun.get("omega_r_source") else "."))
    w.doc.table(["k", "joint", "J_eff,max [kg m^2]", "variation [%]", "actuator TF", "K_P", "K_D"],
                [_tuning_row(k, j, w.c.reference(j["name"])) for k, j in enumerate(tun["joints"], 1)])
    if "whole_range" in tun["joints"][0]:
        w.p("tuning:whole_range", "Over the whole joint range (dense sampling and IPOPT), J_eff lies in: " + "; ".join(
            f"{j['name']} [{j['whole_range']['jeff_min']:.5g}, {j['whole_range']['jeff_max']:.5g}]"
            for j in tun["joints"]) + ".")


def _motion(w: _Writer):
    r = w.runs
    w.h(2, "motion", "The commanded motion")
    for sc in SCENARIOS:
        tr = sample(r.prog, r.model.joint_names, sc)
        w.fig(f"motion_{sc}", lambda title, tr=tr: plot_trajectory(tr), "",
              f"Joint trajectories, scenario `{sc}` ({SCENARIOS[sc].description}); {tr.duration:.1f} s at "
              f"{1000 * tr.period:g} ms.")
    w.p("motion", "In the scaled scenarios the motion program's velocity (or acceleration and jerk) limits are "
                  "multiplied and its end points kept; the moves then become limited by the other bound, so peak "
                  "speeds rise less than the factor.")


def _lti_scenario(w: _Writer, sc: str, res):
    names, f = w.runs.names, w.runs.findings[sc]
    w.h(3, f"lti:{sc}", f"Scenario `{sc}` (A = {res.A:g}, omega_D = {res.omega_d:g} rad/s)")
    w.doc.table(["run"] + [f"max abs e {n}" for n in names] + [f"rms e {n}" for n in names],
                [[lab] + _mrad(res.runs[key].max_abs_error) + _mrad(res.runs[key].rms_error)
                 for key, lab in (("pd", "PD, J_eff,max"), ("pd_jmin", "PD, J_eff,min"), ("ctc", "CTC (T^_L)"),
                                  ("ctc_full", "CTC (inverse dynamics)"))])
    w.doc.table(["gains"] + names, [["K_P"] + [_fmt(v, 4) for v in res.kp], ["K_D"] + [_fmt(v, 4) for v in res.kd],
                                    ["J_eff,max"] + [_fmt(t.jeff_max, 6) for t in res.tuning]])
    if sc == "nominal":
        w.fig("tracking_pd", lambda title: plot_tracking(res, "pd", title),
              "Position tracking with PD, LTI plant at J_eff,max",
              "Reference (blue) and actual (red) positions under PD, LTI plant at J_eff,max.")
        w.fig("errors_jmax_jmin", lambda title: plot_errors(
            res, [("pd", "J_eff,max", "tab:blue"), ("pd_jmin", "J_eff,min", "tab:red")], title),
              "Errors with PD, LTI plant at J_eff,max (blue) and J_eff,min (red)",
              "Errors with PD at the largest and smallest effective inertia.")
    w.fig(f"errors_{sc}", lambda title: plot_errors(res, [("pd", "PD", "tab:blue"), ("ctc", "CTC", "tab:red")], title),
          f"Errors, CTC (red) and PD (blue), A = {res.A:g}, omega_D = {res.omega_d:g}, scenario {sc}",
          f"Errors under CTC (red) and PD (blue), scenario `{sc}`.")
    w.p(f"lti:{sc}", f"PD / CTC max-error ratio {_joined(names, f['ratio_max'], '.3f')}; rms ratio "
                     f"{_joined(names, f['ratio_rms'], '.3f')}; CTC's error is the larger in "
        + ", ".join(f"{100 * s:.0f} %" for s in f["ctc_worse_share"])
        + " of the periods; the inverse-dynamics feedforward cuts CTC's max error by "
        + ", ".join(f"{r:.0f}x" for r in f["full_ratio_max"]) + "." + _torque_sentence(res, w.runs.model))


def _lti(w: _Writer):
    w.h(2, "lti", "PD against computed torque on per-joint LTI plants")
    w.p("lti", "Plant per joint: J_eff qdd_m = tau_m - T_L, at J_eff,max (and at J_eff,min for the second PD run); "
               "load T^_L from the generated functions at the reference (the load torque without the joint's own "
               "d_kk qdd_k), computed every interpolation period and held. PD continuous on the planner's samples "
               "interpolated linearly. Computed torque (CTC): the same PD plus the feedforward of T^_L, while the "
               "plant sees T^_L (1 + A sin(omega_D t)). For each scenario J_eff,max and the gains are recomputed "
               "from its motion. 'CTC (inverse dynamics)' feeds forward T^_L + J_eff(q_r) r qdd_r, the whole "
               "inverse dynamics.")
    for sc, res in w.runs.lti.items():
        _lti_scenario(w, sc, res)


def _nonlinear_summary(r: Runs) -> str:
    nl, lti, model = r.nonlinear, r.lti, r.model
    diff = float(np.max(np.abs(nl["nominal"].runs["pd"].max_abs_error / lti["nominal"].runs["pd"].max_abs_error - 1)))
    lti_over = [sc for sc, res in lti.items() if any(not x["saturated"] for x in torque_exceedances(res, model))]
    nl_sat = [sc for sc, res in nl.items() if any(np.count_nonzero(run.saturation) for run in res.runs.values())]
    failing = [f"`{sc}` ({'; '.join(lost)})" for sc, lost in ((sc, _not_holding(res, model)) for sc, res in nl.items())
               if lost]
    return (f"On the nominal motion the nonlinear plant's PD errors are within {100 * diff:.1f} % of the LTI model's "
            f"at J_eff,max" + (": the per-joint model is good for the slow motion. " if diff < 0.15 else ". ")
            + (f"On the LTI model the {', '.join(f'`{sc}`' for sc in lti_over)} motion(s) ask more motor torque than "
               f"rated; " if lti_over else "No LTI run asks more motor torque than rated; ")
            + (f"on the nonlinear plant the drives saturate in {', '.join(f'`{sc}`' for sc in nl_sat)} (see the "
               f"saturated periods). " if nl_sat else "the nonlinear plant's drives never saturate. ")
            + (f"After the reference stops, held {HOLD_SECONDS:g} s, every run settles within {END_TOLERANCE:g} rad "
               f"of its target." if not failing else
               f"Runs that saturate (a saturated run is never counted as settled) or do not settle within "
               f"{END_TOLERANCE:g} rad of the target {HOLD_SECONDS:g} s after the reference stops: " + "; ".join(failing) + "."))


def _nonlinear(w: _Writer):
    r = w.runs
    w.h(2, "nonlinear", "The nonlinear plant")
    w.p("nonlinear", f"Plant: the coupled {r.model.n}-DoF chain from the generated forward dynamics with the rotors "
                     "reflected, (s D + diag(J_m r^2)) qdd + s (h + g) + diag(B r^2) qd = r (tau_m - A sin(omega_D t) "
                     "T^_L), with the link masses and inertias times s (model mismatch; the controller keeps s = 1). "
                     "The generated C controller runs once per interpolation period and its torque is held; it "
                     "saturates at the rated torques. Both controllers face the same plant.")
    w.doc.table(_error_head(r.names, ["scenario"]),
                [row for sc, res in r.nonlinear.items() for row in _error_rows([sc], res, label=RUN_LABELS.get)])
    w.p("nonlinear:summary", _nonlinear_summary(r))
    for sc in MISMATCH_SCENARIOS:
        res = r.nonlinear[sc]
        w.fig(f"nl_{sc}", lambda title, res=res: plot_errors(
            res, [("pd", "PD", "tab:blue"), ("ctc", "CTC", "tab:red"),
                  ("ctc_full", "CTC (inverse dynamics)", "tab:green")], title),
              f"Nonlinear plant, discrete controller, saturation: scenario {sc}",
              f"Errors on the nonlinear plant, scenario `{sc}`.")


def _heavy_sentence(res, key, model) -> str:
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


def _mass_mismatch(w: _Writer):
    r = w.runs
    w.h(3, "mass_scale", "Model mismatch: link masses and inertias +/-10 %")
    w.doc.table(_error_head(r.names, ["mass scale", "scenario"]),
                [row for (s, sc), res in r.scaled.items() for row in _error_rows([f"{s:g}", sc], res)])
    heavy = [(res, key) for (s, sc), res in r.scaled.items() if s == 1.1
             for key in ("pd", "ctc", "ctc_full") if np.count_nonzero(res.runs[key].saturation)]
    w.p("mass_scale", "With the plant's masses off by 10 %, the feedforward is off by about as much and CTC's "
                      "advantage shrinks" + (_heavy_sentence(*heavy[0], r.model) if heavy else "."))


def _payload(w: _Writer):
    r, model = w.runs, w.runs.model
    last = model.joints[-1].name
    w.h(3, "payload", "Model mismatch: a payload off the last joint's axis")
    w.doc.table(_error_head(r.names, ["scenario"]),
                [row for sc, res in r.payload.items() for row in _error_rows([sc], res)])
    arm = float(np.hypot(PAYLOAD_OFFSET[0], PAYLOAD_OFFSET[1]))
    grav = PAYLOAD_MASS * float(np.linalg.norm(model.gravity)) * arm
    static = grav / (r.lti["nominal"].kp[-1] * model.joints[-1].actuator.gear_ratio)
    w.p("payload", f"The plant carries {PAYLOAD_MASS:g} kg more on `{last}`, {100 * arm:g} cm from its axis "
                   f"(`sdt_sym.model.robot.with_payload`, a second generated model; `sdt-gen simulate --plant-model "
                   f"FILE` takes any model file with the same joints); the controller and its T^_L keep the nominal "
                   f"model. The payload's gravity, up to {grav:.0f} N m on `{last}`, is a static load that no "
                   f"feedforward from the nominal model removes: PD answers it with an error of about "
                   f"{1e3 * static:.3f} mrad (T / (K_P r)).")


def _quantisation(w: _Writer):
    r, model = w.runs, w.runs.model
    w.h(3, "quantisation", "Encoder quantisation")
    rows = []
    for bits, res in r.quantised.items():
        for key in ("pd", "ctc"):
            run = res.runs[key]
            rows.append([f"2^{bits}" if bits else "exact", key] + _mrad(run.max_abs_error)
                        + [_fmt(float(np.max(np.abs(run.tau_motor[:, k]))), 4) for k in range(model.n)]
                        + [str(int(np.count_nonzero(run.saturation)))])
    w.doc.table(["counts/rev", "run"] + [f"max abs e {n}" for n in r.names]
                + [f"max abs tau {n} [N m]" for n in r.names] + ["saturated periods"], rows)
    r_min = min(j.actuator.gear_ratio for j in model.joints)
    lsb = 2 * np.pi / 2**16 / r_min
    exact = r.quantised[0]
    kd_max = max(exact.kd[k] for k in range(model.n) if model.joints[k].actuator.gear_ratio == r_min)
    fine = [b for b in ENCODER_BITS[1:] if np.all(r.quantised[b].runs["pd"].max_abs_error
                                                  <= 1.1 * exact.runs["pd"].max_abs_error)]
    period = r.traj.period
    w.p("quantisation", f"The discrete controller differentiates the encoder reading over one period. At gear ratio "
                        f"{r_min:g} one count of a 16-bit encoder is {1e6 * lsb:.0f} urad, a velocity step of "
                        f"{lsb / period:.3f} rad/s, which K_D = {kd_max:.4g} turns into {kd_max * lsb / period:.4g} "
                        f"N m of torque noise"
        + (f". From 2^{fine[0]} counts per revolution on, the errors stay within 10 % of exact readings."
           if fine else "; none of the resolutions tried keeps the errors within 10 % of exact readings."))


def _structural_rows(study) -> list[list[str]]:
    return [[f"{r['ratio']:g}" + (" (rule)" if r["ratio"] == 0.5 else ""), f"{min(r['min_damping']):.3f}",
             f"{100 * max(0.0, max(r['step_overshoot'])):.1f}", f"{max(r['settling_time']):.3f}",
             f"{1e3 * r['max_abs_error'][-1]:.4f}", f"{1e3 * r['rigid_max_abs_error'][-1]:.4f}"] for r in study]


def _structural(w: _Writer):
    r, study = w.runs, w.runs.structural
    w.h(2, "structural", "A structural mode at omega_r and the rule omega_n <= omega_r / 2")
    w.p("structural", f"Each joint of the LTI plant as a two-mass drive: half of J_eff,max on the sensed drive side, "
                      f"half behind a spring-damper whose frequency with the drive locked is omega_r = "
                      f"{r.tuning['omega_r']:g} rad/s (as a CAD modal analysis gives it), damping ratio 0.02. PD on "
                      f"the drive side with K_P = J_eff,max omega_n^2, K_D = 2 sqrt(K_P J_eff,max). Least damping of "
                      f"the closed-loop poles from python-control on the same model; the step is a 1 mrad reference "
                      f"step from rest; errors are the load side's along the nominal motion.")
    w.doc.table(["omega_n / omega_r", "least damping", "step overshoot [%]", "2 % settling [s]",
                 f"max abs e {r.names[-1]} [mrad]", "same, rigid plant [mrad]"], _structural_rows(study))
    rule = next(x for x in study if x["ratio"] == 0.5)
    worst = study[-1]
    best = min(rule["min_damping"]) >= max(min(x["min_damping"]) for x in study)
    w.p("structural:rule", f"At the rule's limit (omega_n = omega_r / 2) the least damping is "
                           f"{min(rule['min_damping']):.3f}{' (the best of the ratios studied)' if best else ''}, the "
                           f"step settles in {max(rule['settling_time']):.3f} s with "
                           f"{100 * max(0.0, max(rule['step_overshoot'])):.1f} % overshoot. Breaking the rule, the "
                           f"damping falls to {min(worst['min_damping']):.3f} at omega_n = {worst['ratio']:g} "
                           f"omega_r, the load overshoots by {100 * max(worst['step_overshoot']):.0f} % and rings for "
                           f"{max(worst['settling_time']):.2f} s: the higher gain buys a smaller tracking error on "
                           f"the rigid model that the flexible structure does not deliver.")
    w.fig("structural", lambda title: plot_structural(study, r.model.n - 1, r.names[-1]), "",
          "Load-side step responses with a structural mode at omega_r, per omega_n / omega_r.")


def _engine(w: _Writer):
    r, nl = w.runs, w.runs.nonlinear
    w.h(2, "engine", "Simulation engine")
    secs = [run.seconds for res in nl.values() for run in res.runs.values()]
    simulated = [res.traj.duration for res in nl.values() for _ in res.runs]
    factors = np.array(simulated) / np.array(secs)
    w.p("engine", f"The closed loop runs in generated C (`{r.model.name}_sim.c`: the generated controller, the "
                  f"generated plant, RK4), one call per motion. Nonlinear runs in this report: median "
                  f"{np.median(factors):.0f}x real time (range {factors.min():.0f} to {factors.max():.0f}x) at "
                  f"{1000 * r.traj.period:g} ms, one RK4 step per period. `python -m benchmarks.simulate` measures "
                  f"it against the plain Python reference loop.")
    drift = max(float(np.max(np.abs(r.substepped.runs[k].error - nl["nominal"].runs[k].error)))
                for k in r.substepped.runs)
    w.p("engine:substeps", f"Integration error: with 8 RK4 steps per period instead of 1, the nominal nonlinear "
                           f"errors change by at most {drift:.1e} rad, against errors of "
                           f"{1e3 * float(np.min(nl['nominal'].runs['pd'].max_abs_error)):.2f} mrad and more.")


def cueing_section(w, model, cueing: dict) -> None:
    """The motion-cueing section (``w``: a writer with ``h``, ``p``, ``fig`` and ``doc``): the flight, the
    washout's settings, the perception score per channel, the limits and the nonlinear closed loop."""
    from sdt_sym.report.plots import CUEING_FIGURES, plot_cueing

    fl, res, sc, loop = cueing["flight"], cueing["result"], cueing["score"], cueing["loop"]
    name = fl.name or fl.source
    w.h(2, "cueing", f"Motion cueing: flight {literal(name)}")
    w.p("cueing", f"Flight {literal(name)}" + (f" ({literal(fl.title)})" if fl.title else "")
        + f", {fl.duration:.3g} s, {len(fl.t)} samples"
        + (" (an aircraft state log converted to the head frame)" if fl.kind == "aircraft" else "")
        + ", cued on this model by the classical washout (`sdt-gen cue`; docs/flight-format.md). "
        + " ".join(f"{literal(n[0].upper() + n[1:])}." for n in res.notes)
        + " The perception model (docs/perception.md) runs on the flight's own cues and on the SDT's (the "
          "specific force and rates at the head from the generated point kinematics); per channel the RMS and "
          "peak of the SDT's minus the flight's, in the head frame H, and the share of the flight's samples "
          "where the difference is within the channel's detection threshold.")
    w.doc.table(["channel", "unit", "RMS", "peak", "threshold", "within threshold [%]"],
                [[c.label, c.unit, f"{c.rms:.4g}", f"{c.peak:.4g}", f"{c.threshold:.3g}", f"{100 * c.within:.1f}"]
                 for c in sc.channels])
    if cueing["violations"]:
        w.p("cueing:limits", "The trajectory exceeds: " + "; ".join(cueing["violations"]) + ".")
    else:
        w.p("cueing:limits", "The trajectory keeps every joint limit and motor rating.")
    margins = ", ".join(f"`{n}` " + ("n/a" if m is None else f"{100 * m:.1f} %")
                        for n, m in zip(model.joint_names, loop.torque_margin))
    w.p("cueing:loop", f"Nonlinear closed loop (the generated controller with the inverse dynamics fed forward, "
                       f"discrete, saturation at the rated torques, the cabin scenario's load error): "
                       f"{loop.status}; max |e| {_joined(model.joint_names, [1e3 * e for e in loop.max_error], '.4f')} "
                       f"mrad; torque margins (1 - peak / rated) {margins}."
                       + ("" if not loop.problems else " " + "; ".join(loop.problems) + "."))
    for stem, keys in CUEING_FIGURES:
        w.fig(f"cueing_{stem}", lambda title, keys=keys: plot_cueing(sc, keys, plain(title)),
              f"{literal(name)}: perceived in the SDT against the flight (head frame H)",
              f"Perceived in the SDT (blue) against the flight (black, its detection band shaded): "
              f"{', '.join(k.replace('_', ' ') for k in keys)}.")


def _cueing(w: _Writer):
    if w.runs.cueing is not None:
        cueing_section(w, w.runs.model, w.runs.cueing)


#: The sections in order, each ``(name, writer)``; :meth:`Commentary.after` runs after each.
SECTIONS = (("intro", _intro), ("tuning", _tuning), ("motion", _motion), ("lti", _lti), ("nonlinear", _nonlinear),
            ("mass_scale", _mass_mismatch), ("payload", _payload), ("quantisation", _quantisation),
            ("structural", _structural), ("engine", _engine), ("cueing", _cueing))


def build_report(model, motion: str = "typical", log=None, commentary: Commentary | None = None,
                 omega_r_source: str | None = None, flight=None):
    """Compute everything and return ``(blocks, figures, data)``; ``commentary``
    (default: none) adds what a layer above has to say about this model; ``flight`` adds the
    motion-cueing section."""
    c = commentary or Commentary()
    runs = compute(model, motion, log, omega_r_source, flight)
    c.start(runs)
    doc = Document()
    w = _Writer(doc, runs, c)
    for name, write in SECTIONS:
        write(w)
        c.after(name, doc, runs)
    doc.p(f"Report computed in {time.perf_counter() - runs.started:.1f} s.")
    data = {"tuning": runs.tuning, "findings": runs.findings, "structural": [
        {k: v for k, v in r.items() if k not in ("step_t", "step_load")} for r in runs.structural]}
    if runs.cueing is not None:
        loop = runs.cueing["loop"]
        data["cueing"] = {"flight": runs.cueing["flight"].name, "method": runs.cueing["result"].method,
                          "score": runs.cueing["score"].as_dict(), "violations": runs.cueing["violations"],
                          "closed_loop": {"status": loop.status, "max_abs_error_rad": list(loop.max_error),
                                          "torque_margin": list(loop.torque_margin)}}
    data.update(c.data(runs))
    return doc.blocks, doc.figs, data


#: The marks around text the report did not write (see :func:`literal`); a title cannot
#: hold them (control characters), a name neither.
_LIT_OPEN, _LIT_CLOSE = "\x02", "\x03"
_LIT = re.compile("\x02([^\x02\x03]*)\x03")


def literal(text) -> str:
    """``text`` from a file or the user (a title, a name, a file name) marked so that
    both renderings show it as it is: Markdown-escaped in ``report.md`` (no heading,
    link, image or HTML of its own), HTML-escaped in ``report.html``.  Not for use
    inside a code span."""
    return _LIT_OPEN + str(text).replace(_LIT_OPEN, "").replace(_LIT_CLOSE, "") + _LIT_CLOSE


def plain(text: str) -> str:
    """``text`` with the marks of :func:`literal` dropped (for plot titles, ``<title>``)."""
    return _LIT.sub(lambda m: m.group(1), text)


def md_literal(text) -> str:
    """``text`` as literal Markdown (:func:`sdt_sym.codegen.emit.markdown_text`); an
    identifier (a letter, then letters, digits and ``_``) is kept as it is, since
    CommonMark makes no emphasis of underscores inside a word."""
    from sdt_sym.codegen.emit import markdown_text

    s = str(text)
    return s if re.fullmatch(r"[A-Za-z][A-Za-z0-9_]*", s) else markdown_text(s)


def _md_text(text: str) -> str:
    return _LIT.sub(lambda m: md_literal(m.group(1)), text)


def _md(blocks, figdir: str) -> str:
    out = []
    t = _md_text
    for b in blocks:
        if b[0] == "h":
            out.append("#" * b[1] + " " + t(b[2]))
        elif b[0] == "p":
            out.append(t(b[1]))
        elif b[0] == "table":
            head, rows = b[1], b[2]
            out.append("| " + " | ".join(map(t, head)) + " |\n|" + "---|" * len(head) + "\n"
                       + "\n".join("| " + " | ".join(map(t, r)) + " |" for r in rows))
        elif b[0] == "img":
            out.append(f"![{t(b[2])}]({figdir}/{b[1]}.png)\n\n*{t(b[2])}*")
    return "\n\n".join(out) + "\n"


def _inline(text: str) -> str:
    """The Markdown this report uses inline (**bold**, `code`), as HTML; the
    :func:`literal` parts escaped and nothing else."""
    kept: list[str] = []

    def hold(m):
        kept.append(html.escape(m.group(1), quote=False))
        return f"\x04{len(kept) - 1}\x05"

    t = html.escape(_LIT.sub(hold, text), quote=False)
    t = re.sub(r"\*\*(.+?)\*\*", r"<strong>\1</strong>", t)
    t = re.sub(r"`(.+?)`", r"<code>\1</code>", t)
    return re.sub("\x04([0-9]+)\x05", lambda m: kept[int(m.group(1))], t)


def _html(blocks, figs: dict[str, bytes], title: str) -> str:
    out = [f"<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>{html.escape(plain(title))}</title>",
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
            out.append(f"<figure><img alt=\"{html.escape(plain(b[2]))}\" src=\"data:image/png;base64,{data}\">"
                       f"<figcaption>{_inline(b[2])}</figcaption></figure>")
    out.append("</body></html>")
    return "\n".join(out) + "\n"


def write_report(model, motion: str, out: Path, log=None, force: bool = False,
                 commentary: Commentary | None = None, omega_r_source: str | None = None,
                 flight=None) -> list[Path]:
    """Compute the report, then write ``report.md``, ``report.html``, ``report.json`` and
    ``figures/*.png`` into ``out`` (each file whole; nothing is written before all is computed).

    ``out`` is a new folder or one ``sdt-gen`` wrote results into before: a file there
    that it did not write (its record, :data:`sdt_sym.files.RECORD`) or that
    changed since is overwritten only with ``force``; that is checked before the
    report is computed and again, for every file, before anything is written.
    Raises :class:`sdt_sym.files.FolderError` (a ValueError) otherwise.  ``commentary``, ``flight``:
    as for :func:`build_report`.
    """
    import json

    names = ["report.md", "report.html", "report.json"]
    check_result_folder(out, names, force, "sdt-gen report")
    blocks, figs, data = build_report(model, motion, log=log, commentary=commentary, omega_r_source=omega_r_source,
                                      flight=flight)
    out = Path(out)
    title = blocks[0][2]
    files: dict[str, bytes | str] = {f"figures/{key}.png": png for key, png in figs.items()}
    files["report.md"] = _md(blocks, "figures")
    files["report.html"] = _html(blocks, figs, title)
    files["report.json"] = json.dumps(data, indent=2, default=float) + "\n"
    written = write_result_folder(out, files, force, "sdt-gen report")
    return [p for p in written if p.name in names]
