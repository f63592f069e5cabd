"""`sdt-gen readings`: the scaled runs under every reading, the time-varying actuator of
Fig. 6, and the sensitivity to the unpublished mass properties, as one document.

:func:`study` computes the parts asked for and returns the JSON document, the
Markdown text (:func:`markdown`, sections a report can include) and the plots by
file name.  Nothing here writes files; the command does, under the result-folder
rule.
"""
from __future__ import annotations

import numpy as np

from sdt_sym.control.generated import dynamics_for
from sdt_sym.paper.data import is_paper_machine
from sdt_sym.paper.actuator import inertia_band, plot_band
from sdt_sym.paper.readings import markdown_section, readings_table
from sdt_sym.paper.sensitivity import balanced, compare, variation_root, with_com_offset

__all__ = ["PARTS", "band_section", "file_names", "json_document", "markdown", "sensitivity_section", "study"]

PARTS = ("readings", "band", "sensitivity")
#: The scenarios of the Fig. 6 study.
BAND_SCENARIOS = ("nominal", "vel_x20", "acc_x50")
#: The unbalanced cabin of the sensitivity study: its centre of mass this far along the cabin frame's x [m].
CABIN_OFFSET = 0.05
#: Table 1's variation of joint 1, the target of the root find.
TABLE1_VARIATION_J1 = 0.4356


def file_names(parts) -> list[str]:
    """The files ``--out`` receives for ``parts``."""
    names = ["readings.md", "readings.json"]
    if "band" in parts:
        names += [f"jeff_band_{sc}.png" for sc in BAND_SCENARIOS]
    return names


def study(model, program, parts=PARTS, log=None) -> tuple[dict, str, dict[str, bytes]]:
    """(JSON document, Markdown, plots by file name) of the parts asked for."""
    dyn = dynamics_for(model)
    doc = {"model": model.name, "motion": program.name, "joints": list(model.joint_names)}
    md, files = [], {}
    if "readings" in parts:
        rows = readings_table(model, dyn, program, progress=log)
        doc["readings"] = [r.as_dict() for r in rows]
        md.append(markdown_section(rows, model))
    if "band" in parts:
        bands = []
        for sc in BAND_SCENARIOS:
            if log:
                log(f"J_eff(q(t)) plant, scenario {sc}")
            b = inertia_band(model, dyn, program, sc)
            bands.append(b)
            files[f"jeff_band_{sc}.png"] = plot_band(b)
        doc["jeff_band"] = [b.as_dict() for b in bands]
        md.append(band_section(bands))
    if "sensitivity" in parts:
        if not is_paper_machine(model):
            doc["sensitivity"] = None
            md.append("## Sensitivity to the mass properties\n\nRun for the paper's machine only (the target "
                      "is Table 1's variation of its joint 1).\n")
        else:
            cabin = model.joint_names[-1]
            models = {"balanced gimbals (g = 0)": balanced(model),
                      f"cabin centre of mass {100 * CABIN_OFFSET:g} cm off": with_com_offset(
                          model, cabin, (CABIN_OFFSET, 0.0, 0.0), name=f"{model.name}_cabin_offset")}
            cmp = compare(models, program, log=log)
            root = variation_root(model, program, model.joint_names[0], model.joint_names[1],
                                  TABLE1_VARIATION_J1, log=log)
            root.pop("model")
            doc["sensitivity"] = {"compare": cmp, "variation_root": root, "cabin_offset": CABIN_OFFSET}
            md.append(sensitivity_section(cmp, root, model))
    return doc, markdown(md), files


def markdown(sections: list[str]) -> str:
    return "\n".join(sections)


def _cells(values, fmt=".3g") -> str:
    return " ".join(f"{v:{fmt}}" for v in values)


def band_section(bands) -> str:
    """Where the J_eff(q(t)) plant's PD errors fall between the J_eff,min and J_eff,max curves."""
    names = ", ".join(bands[0].joint_names) if bands else ""
    lines = ["## The actuator model of Fig. 6 with J_eff(q(t))", "",
             "PD on three per-joint plants of eq. (5) with the same gains (eqs. 7, 8 at J_eff,max): J_eff,max and "
             "J_eff,min held (the compiled engine), and J_eff(q(t)) of eq. (4) along the motion "
             "(`sdt_sym.paper.actuator.lti_run`, numpy RK4, the plant's own q; decoupled per joint). Per joint "
             f"({names}):", "",
             "| scenario | J_eff variation [%] | periods inside the band [%] | worst distance outside [mrad] | "
             "widest band where outside [% of max error] | max error J_max / J(q(t)) / J_min [mrad] |",
             "|---|---|---|---|---|---|"]
    for b in bands:
        d = b.as_dict()
        var = [100 * (a - c) / a for a, c in zip(b.jeff_max, b.jeff_min)]
        me = d["max_abs_error"]
        errs = " ; ".join(f"{1e3 * x:.4g} / {1e3 * y:.4g} / {1e3 * z:.4g}"
                          for x, y, z in zip(me["jeff_max"], me["time_varying"], me["jeff_min"]))
        lines.append(f"| {b.scenario} | {_cells(var, '.2f')} | {_cells([100 * x for x in b.inside_share], '.2f')} | "
                     f"{_cells([1e3 * x for x in b.outside_worst], '.2g')} | "
                     f"{_cells([100 * x for x in b.outside_band_width], '.2g')} | {errs} |")
    lines.append("")
    return "\n".join(lines) + "\n"


def sensitivity_section(cmp: dict, root: dict, model) -> str:
    names = ", ".join(model.joint_names)
    lines = ["## Sensitivity to the unpublished mass properties", "",
             f"Per joint ({names}); PD / CTC is the max-error ratio on the LTI plant (> 1: computed torque better).",
             "", "| model | J_eff variation [%] | peak gravity torque [N m] | motor torque / rating, nominal | "
             "PD/CTC nominal | PD/CTC vel_x20 | PD/CTC acc_x50 | PD/CTC nominal, nonlinear |",
             "|---|---|---|---|---|---|---|---|"]
    for label, row in cmp.items():
        lines.append(f"| {label} | {_cells([100 * v for v in row['variation']], '.2f')} | "
                     f"{_cells(row['gravity_peak'], '.3g')} | {_cells(row['torque_ratio']['nominal'], '.2f')} | "
                     f"{_cells(row['lti_pd_over_ctc']['nominal'])} | {_cells(row['lti_pd_over_ctc']['vel_x20'])} | "
                     f"{_cells(row['lti_pd_over_ctc']['acc_x50'])} | "
                     f"{_cells(row.get('nonlinear_nominal_pd_over_ctc', []))} |")
    s = root["spin_torque"]
    lines += ["", f"Joint 1's J_eff varies by {100 * root['target']:.2f} % (Table 1) when the {root['link']} link's "
              f"centre of mass is {root['offset']:.3f} m off its axis in the most favourable direction "
              f"(the gondola's, {root['carried_mass']:g} kg, then {root['carried_com_offset']:.3f} m off); a copy "
              f"generated there gives {100 * root['variation_generated']:.4f} %. At 0.4 m the variation is "
              f"{100 * root['variation_at_0.4_m']['min']:.1f} to {100 * root['variation_at_0.4_m']['max']:.1f} % "
              f"depending on the direction. With that offset J_eff,max of joint 1 is {root['jeff_max']:.3f} kg m^2 "
              f"(Table 1: 3.62), and with the arm at {s['arm_speed']:g} rad/s the {root['link']} motor needs up to "
              f"{s['peak']:.4g} N m (rated {s['rating']:g} N m).", ""]
    return "\n".join(lines) + "\n"


def _finite(x):
    """JSON has no NaN or infinity: those become None."""
    if isinstance(x, dict):
        return {k: _finite(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_finite(v) for v in x]
    if isinstance(x, float) and not np.isfinite(x):
        return None
    return x


def json_document(doc: dict) -> str:
    import json

    return json.dumps(_finite(doc), indent=2) + "\n"
