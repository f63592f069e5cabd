"""The paper's comparisons: its Table 1 beside the computed tuning, its figure numbers,
its findings in words beside ours in numbers, and a verdict on each of its runs.

All of it is for the paper's machine only (:func:`sdt_sym.paper.data.is_paper_machine`);
for any other model :func:`commentary_for` gives the generic report's empty
commentary and :func:`with_table1` leaves the tuning as computed.
"""
from __future__ import annotations

import numpy as np

from sdt_sym.report import document
from sdt_sym.report.document import Commentary, Document, Runs
from sdt_sym.paper.data import RUNS, TITLE, is_paper_machine, table1_by_joint

__all__ = ["PaperCommentary", "commentary_for", "tune_header", "verdicts", "with_table1", "write_report"]

_HEADINGS = {
    "tuning": "Table 1: effective inertias and PD gains",
    "motion": "Fig. 2: the commanded motion",
    "lti": "Figs. 5-9: PD against computed torque on the paper's LTI models",
    "nonlinear": "Past the paper: the nonlinear plant",
    "payload": "Model mismatch: a heavier pilot, seated off the axis",
    "structural": "Past the paper: a structural mode at omega_r and the rule omega_n <= omega_r / 2",
}

_PARAGRAPHS = {
    "intro": "{text} The paper's values stand beside ours in brackets wherever it prints numbers (\"" + TITLE
             + "\"). Its Figs. 5-9 are plots without numbers, so their findings are compared in words, ours in "
               "numbers.",
    "tuning": "{text} These are eqs. (4), (8) and (7) of the paper; its Table 1's values in brackets.",
    "motion": "Reading of the paper's 'velocities x20' and 'accelerations x50': the motion program's velocity (or "
              "acceleration and jerk) limits are scaled and its end points kept; the moves then become limited by "
              "the other bound, so peak speeds rise less than 20 times.",
    "lti": "Plant: eq. (5) per joint, J_eff qdd_m = tau_m - T_L, at J_eff,max (and at J_eff,min for Fig. 6); load "
           "T^_L of eq. (3) from the generated functions at the reference, computed every interpolation period and "
           "held. PD continuous on the planner's samples interpolated linearly. Computed torque (CTC): the same PD "
           "plus the feedforward of T^_L, while the plant sees T^_L (1 + A sin(omega_D t)). For each scenario "
           "J_eff,max and the gains are recomputed from its motion, as the paper does for Figs. 8 and 9. Past the "
           "paper, 'CTC (inverse dynamics)' feeds forward T^_L + J_eff(q_r) r qdd_r, the whole of eq. (2).",
}


def _figure_of(key: str) -> tuple[str, str] | None:
    """The paper's file key and figure number for a generic figure key, if it has one."""
    if key == "tracking_pd":
        return "fig5", "Fig. 5"
    if key == "errors_jmax_jmin":
        return "fig6", "Fig. 6"
    if key.startswith("motion_"):
        return f"fig2_{key[7:]}", "Fig. 2"
    if key.startswith("errors_") and key[7:] in RUNS:
        return f"fig_{key[7:]}", RUNS[key[7:]].figure
    return None


def verdicts(runs: Runs) -> dict:
    """Whether each of the paper's three findings is reproduced, from the LTI runs' numbers."""
    nom, vel, acc = (runs.findings[sc] for sc in ("nominal", "vel_x20", "acc_x50"))
    dev = max(abs(r - 1) for r in nom["ratio_max"])
    grows = all(v > n for v, n in zip(vel["ratio_max"], nom["ratio_max"]))
    strong = min(vel["ratio_max"]) > 2
    return {
        "nominal": "reproduced" if dev < 0.10 and min(nom["ctc_worse_share"]) > 0 else "not reproduced",
        "vel_x20": "reproduced" if grows and strong else ("reproduced in direction, smaller in size" if grows
                                                          else "not reproduced"),
        "acc_x50": "reproduced" if min(acc["ratio_max"]) > 1.3 else "not reproduced",
    }


def _findings(doc: Document, runs: Runs):
    """The verdicts on Figs. 7, 8 and 9, each with the numbers behind it."""
    v = verdicts(runs)
    nom, vel, acc = (runs.findings[sc] for sc in ("nominal", "vel_x20", "acc_x50"))
    doc.h(3, "Findings")
    dev = max(abs(r - 1) for r in nom["ratio_max"])
    doc.p(f"**Slow motion (nominal): {v['nominal']}.** CTC's max error is within {100 * dev:.1f} % of PD's on "
          f"every joint, and CTC is the worse of the two in {100 * min(nom['ctc_worse_share']):.0f} to "
          f"{100 * max(nom['ctc_worse_share']):.0f} % of the periods (the paper: no better, in some segments "
          f"slightly worse, from the 5 % load error).")
    speed = np.abs(runs.lti["vel_x20"].traj.qd).max(axis=0) / np.abs(runs.lti["nominal"].traj.qd).max(axis=0)
    doc.p(f"**Velocities x20: {v['vel_x20']}.** CTC's max error is {min(vel['ratio_max']):.2f} to "
          f"{max(vel['ratio_max']):.2f} times smaller than PD's (against {min(nom['ratio_max']):.2f} to "
          f"{max(nom['ratio_max']):.2f} on the slow motion). With the limits scaled, peak joint speeds rise "
          f"{speed.min():.1f} to {speed.max():.1f} times, not 20 (the moves become acceleration-bound), and the "
          f"velocity torques in T^_L with them.")
    doc.p(f"**Accelerations x50: {v['acc_x50']}.** PD / CTC = {min(acc['ratio_max']):.3f} to "
          f"{max(acc['ratio_max']):.3f}. The error left to both controllers is J_eff qdd_r / K_P, the joint's own "
          f"inertia, which the paper's feedforward T^_L leaves out by construction (eq. 3 subtracts d_kk qdd_k); "
          f"feeding it forward too cuts the error {min(acc['full_ratio_max']):.0f} to "
          f"{max(acc['full_ratio_max']):.0f} times."
          + ("" if v["acc_x50"] == "reproduced" else
             " The paper's gain on this motion needs coupling torques (d_jk qdd_j, j != k) comparable to J_eff qdd, "
             "which this model's chain, with balanced gimbals, does not have."))


def _table1_match(doc: Document, runs: Runs, table1: dict):
    dev = max(abs(j["jeff_max"] / table1[j["name"]]["jeff_max"] - 1) for j in runs.tuning["joints"])
    head = (f"J_eff,max matches the paper within {100 * dev:.3f} % on every joint (the mass properties are fitted "
            f"to it: `sdt-gen calibrate`)." if dev < 0.01 else
            f"J_eff,max differs from the paper's by up to {100 * dev:.1f} % (`sdt-gen calibrate` fits the mass "
            f"properties to it).")
    doc.p(head + " The variations do not match and are not forced: the paper's link geometry is unpublished, and "
                 "on a rigid chain the last joint's d_44 is constant (0 %).")


def _readings(doc: Document, runs: Runs) -> None:
    """Every reading of the scaled runs on the LTI plant (:mod:`sdt_sym.paper.readings`), and
    which of them show Figs. 8 and 9; the nonlinear plant's column is in `sdt-gen readings`."""
    from sdt_sym.paper.readings import markdown_section, readings_table

    rows = readings_table(runs.model, runs.dyn, runs.prog, plants=("lti",))
    table: list[str] = []
    for line in markdown_section(rows, runs.model, command="sdt-gen readings").splitlines():
        if line.startswith("|"):
            table.append(line)
            continue
        if table:
            cells = [[c.strip() for c in row.strip("|").split("|")] for row in table if not row.startswith("|---")]
            doc.table(cells[0], cells[1:])
            table = []
        if line.startswith("## "):
            doc.h(2, line[3:])
        elif line.startswith("- "):
            doc.p(line[2:])
        elif line.strip():
            doc.p(line)


class PaperCommentary(Commentary):
    """The report of the paper's machine: its headings, figure numbers, Table 1 in
    brackets, its findings beside ours and the verdicts."""

    def __init__(self, model):
        self.table1 = table1_by_joint(model)
        self.runs: Runs | None = None

    def start(self, runs: Runs) -> None:
        self.runs = runs

    def title(self, runs: Runs) -> str:
        return f"{document.literal(runs.model.title or runs.model.name)}: the paper's results, reproduced"

    def heading(self, key: str, text: str) -> str:
        sc = key[4:] if key.startswith("lti:") else None
        if sc in RUNS:
            run, ours = RUNS[sc], self.runs.lti[sc]
            return (f"Scenario `{sc}` ({run.figure}: A = {ours.A:g} [{run.A:g}], omega_D = {ours.omega_d:g} "
                    f"[{run.omega_d:g}] rad/s)")
        return _HEADINGS.get(key, text)

    def paragraph(self, key: str, text: str) -> str:
        sc = key[4:] if key.startswith("lti:") else None
        if sc in RUNS:
            return f"The paper: {RUNS[sc].says}. Ours: {text}"
        return _PARAGRAPHS[key].format(text=text) if key in _PARAGRAPHS else text

    def figure(self, key: str, title: str, caption: str) -> tuple[str, str, str]:
        fig = _figure_of(key)
        if fig is None:
            return key, title, caption
        return fig[0], (f"{fig[1]}: {title}" if title else title), f"{fig[1]}: {caption}"

    def reference(self, joint: str) -> dict | None:
        return self.table1.get(joint)

    def after(self, section: str, doc: Document, runs: Runs) -> None:
        if section == "tuning":
            _table1_match(doc, runs, self.table1)
        elif section == "lti":
            _findings(doc, runs)
            _readings(doc, runs)

    def data(self, runs: Runs) -> dict:
        return {"tuning": with_table1(runs.tuning, runs.model), "verdicts": verdicts(runs)}


def commentary_for(model) -> Commentary:
    """The paper's commentary for the paper's machine; the generic (empty) one otherwise."""
    return PaperCommentary(model) if is_paper_machine(model) else Commentary()


def with_table1(doc: dict, model) -> dict:
    """The tuning document of :func:`sdt_sym.control.tuning.tuning_result` with Table 1's
    row as ``"paper"`` beside each joint of the paper's machine; ``doc`` itself otherwise."""
    table1 = table1_by_joint(model)
    if not table1:
        return doc
    return dict(doc, joints=[dict(j, paper=table1[j["name"]]) for j in doc["joints"]])


def tune_header(model, traj, doc: dict, rule: str) -> str:
    """The first line of `sdt-gen tune`: Table 1 and the paper's equations for the paper's
    machine, what was computed for any other model."""
    wr = doc["omega_r"]
    if any("paper" in j for j in doc["joints"]):
        return (f"Table 1 for {model.name}, motion {traj.motion}, scenario {traj.scenario.name}; omega_r = {wr:g} "
                f"rad/s; gains by eqs. (7), (8) ({rule} rule); paper's values in brackets")
    kp = "J_eff,max" if rule == "paper" else "J_eff,min"
    return (f"Effective inertias and PD gains for {model.name}, motion {traj.motion}, scenario {traj.scenario.name}; "
            f"omega_r = {wr:g} rad/s; K_P = J_eff omega_r^2 / 4 at {kp}, K_D = 2 sqrt(K_P J_eff,max)")


def write_report(model, motion: str, out, log=None, force: bool = False, omega_r_source: str | None = None,
                 flight=None):
    """:func:`sdt_sym.report.document.write_report` with the commentary this model gets (``flight``: a flight
    for the motion-cueing section)."""
    return document.write_report(model, motion, out, log=log, force=force, commentary=commentary_for(model),
                                 omega_r_source=omega_r_source, flight=flight)

