"""Every reading of the paper's scaled runs, side by side.

The paper runs its typical motion with "velocities multiplied by 20" (Fig. 8) and
"accelerations multiplied by 50" (Fig. 9) without saying what is multiplied.  The
phrase has four readings, and each gives another reference to track:

``limits``     the planner's limits scaled (``qd_max`` x20, or ``qdd_max`` and
               ``jerk_max`` x50), end points kept: the bundled scenarios
               ``vel_x20`` and ``acc_x50``.  A move only gets as fast as its other
               limit lets it, so the peaks rise by less than the factor.
``time``       the same curve played faster, ``q_s(t) = q(c t)``: ``c = 20`` gives
               qd x20 and qdd x400; ``c = sqrt(50)`` gives qd x7.07 and qdd x50.
``magnitude``  the curve stretched, ``q_s = q_0 + c (q - q_0)``: q, qd and qdd all
               x c (same times).
``signal``     the nominal reference tracked, with only the velocity (or
               acceleration) fed to eq. (3) multiplied: T^_L, the LTI plant's load
               and the computed torque's feedforward, comes from ``(q_r, 20 qd_r,
               qdd_r)`` (or ``50 qdd_r``).  Kinematically inconsistent, and flagged
               so.  The compiled engine takes one reference for both the PD and
               eq. (3), so this reading runs on the per-joint plant of
               :func:`sdt_sym.paper.actuator.lti_run` (the engine's LTI plant, to
               the bit, with a separate reference for eq. 3); LTI plant only.
``signal_reference``  the same arrays scaled in the whole reference given to the
               engine: the PD's derivative term ``K_D r (qd_r - qd)`` sees them too.
               Also inconsistent.

For each reading :func:`readings_table` gives the achieved peak qd and qdd factors
against the nominal motion, the motor torque eq. (2) asks along the reference
against the ratings, and PD against computed torque (max-error ratio per joint) on
the paper's LTI plant and on the nonlinear plant (saturation at the ratings).  The
gains are retuned on each reading's own q (eqs. 4, 7, 8), as the paper does for
Figs. 8 and 9, and the load error is the scaled runs' A = 0.125, omega_D = 100 rad/s.

:func:`reproduces` says whether a reading shows the figures' claim, CTC markedly
better than PD (:data:`MARKED_RATIO`).  :func:`markdown_section` renders the table
as Markdown for a report.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from sdt_sym.model.motion import SCENARIOS, Scenario, Trajectory, sample
from sdt_sym.model.options import Feedforward, Plant
from sdt_sym.runtime.engine import SimOptions, SimulationError, engine_for
from sdt_sym.control.feasibility import check_limits
from sdt_sym.control.tuning import tune
from sdt_sym.paper.actuator import lti_run

__all__ = ["MARKED_RATIO", "PAPER_CLAIMS", "READINGS", "Reading", "ReadingResult", "markdown_section",
           "motor_torque", "reading_reference", "readings_table", "reproduces", "run_reading"]

#: What the paper's text says of its two scaled runs (the figures carry no numbers).
PAPER_CLAIMS = {
    "vel_x20": ("Fig. 8", "errors of computed torque are significantly smaller"),
    "acc_x50": ("Fig. 9", "computed torque is compared with PD; the conclusion: significant improvement at "
                          "higher speeds"),
}
#: A reading shows the figures' claim when PD's max error is at least this many times computed
#: torque's on every joint of the paper's LTI plant: CTC's error at most 80 % of PD's.
MARKED_RATIO = 1.25


@dataclass(frozen=True)
class Reading:
    """One reading of a scaled run: ``kind`` in ``limits``, ``time``, ``magnitude``, ``signal``,
    ``signal_reference``."""

    key: str
    run: str                 # the paper's run: "vel_x20" or "acc_x50"
    kind: str
    label: str

    @property
    def factor(self) -> float:
        """The paper's factor: 20 on velocities, 50 on accelerations."""
        return 20.0 if self.run == "vel_x20" else 50.0

    @property
    def on(self) -> str:
        return "qd" if self.run == "vel_x20" else "qdd"

    @property
    def consistent(self) -> bool:
        """False: the reference's qd or qdd is not the derivative of its q."""
        return not self.kind.startswith("signal")

    @property
    def time_factor(self) -> float:
        """``c`` of ``q(c t)`` for the time reading: 20, or sqrt(50) so that qdd is x50."""
        return self.factor if self.on == "qd" else math.sqrt(self.factor)


READINGS = (
    Reading("vel_limits", "vel_x20", "limits", "planner's qd_max x20 (vel_x20)"),
    Reading("vel_time", "vel_x20", "time", "time scaling t -> t/20"),
    Reading("vel_magnitude", "vel_x20", "magnitude", "magnitude x20 (q, qd, qdd)"),
    Reading("vel_signal", "vel_x20", "signal", "only the qd fed to eq. (3) x20"),
    Reading("vel_signal_reference", "vel_x20", "signal_reference", "qd of the whole reference x20 (PD and eq. 3)"),
    Reading("acc_limits", "acc_x50", "limits", "planner's qdd_max, jerk_max x50 (acc_x50)"),
    Reading("acc_time", "acc_x50", "time", "time scaling t -> t/sqrt(50)"),
    Reading("acc_magnitude", "acc_x50", "magnitude", "magnitude x50 (q, qd, qdd)"),
    Reading("acc_signal", "acc_x50", "signal", "only the qdd fed to eq. (3) x50"),
    Reading("acc_signal_reference", "acc_x50", "signal_reference", "qdd of the whole reference x50 (PD and eq. 3)"),
)


def reading_reference(reading: Reading, program, joint_names) -> Trajectory:
    """The reference of one reading, sampled at the program's interpolation period.

    Its ``scenario`` carries the paper's A and omega_D of the scaled run and the
    reading's key as name.
    """
    base = SCENARIOS[reading.run]
    sc = Scenario(reading.key, 1.0, 1.0, base.A, base.omega_d, reading.label)
    T = program.interpolation_period
    if reading.kind == "limits":
        return dataclasses.replace(sample(program, joint_names, reading.run), scenario=sc)
    if reading.kind == "time":
        c = reading.time_factor
        slow = sample(program, joint_names, "nominal", period=c * T)   # q at t = c i T, i = 0, 1, ...
        t = np.arange(len(slow.t)) * T
        spans = tuple(tuple((a / c, b / c) for a, b in joint) for joint in slow.segment_times)
        return dataclasses.replace(slow, t=t, qd=c * slow.qd, qdd=c * c * slow.qdd, period=T, scenario=sc,
                                   segment_times=spans)
    nom = sample(program, joint_names, "nominal")
    c = reading.factor
    if reading.kind == "magnitude":
        q0 = nom.q[0]
        return dataclasses.replace(nom, q=q0 + c * (nom.q - q0), qd=c * nom.qd, qdd=c * nom.qdd, scenario=sc)
    if reading.kind.startswith("signal"):
        if reading.on == "qd":
            return dataclasses.replace(nom, qd=c * nom.qd, scenario=sc)
        return dataclasses.replace(nom, qdd=c * nom.qdd, scenario=sc)
    raise ValueError(f"unknown kind of reading {reading.kind!r}")


def motor_torque(traj, model, dyn) -> np.ndarray:
    """Motor torque eq. (2) asks along a reference, without friction: ``J_m r qdd + tau / r``
    (the same as :func:`~sdt_sym.control.feasibility.check_limits`), (K, n)."""
    tau = dyn.inverse_dynamics(traj.q, traj.qd, traj.qdd)
    jm = np.array([j.actuator.rotor_inertia for j in model.joints])
    r = np.array([j.actuator.gear_ratio for j in model.joints])
    return jm * r * traj.qdd + tau / r


@dataclass
class ReadingResult:
    """One row of the table; per-joint lists in model order."""

    reading: Reading
    duration: float
    qd_factor: list[float] | None          # achieved peak |qd| / nominal peak |qd| (None: inconsistent;
                                            # NaN for a joint the nominal motion does not move)
    qdd_factor: list[float] | None
    fed_factor: float                       # what multiplies the arrays the controller is given
    torque_ratio: list[float | None]        # peak |eq. (2)| / rated torque
    violations: list[str]                   # check_limits along the reference
    jeff_max: list[float]
    lti: dict[str, list[float]] = field(default_factory=dict)         # "pd", "ctc": max |e| [rad]
    nonlinear: dict[str, list[float] | None] = field(default_factory=dict)   # None: the loop diverged
    nonlinear_saturated: dict[str, list[float]] = field(default_factory=dict)   # share of periods per joint
    nonlinear_problem: dict[str, str] = field(default_factory=dict)

    @property
    def lti_ratio(self) -> list[float]:
        return (np.array(self.lti["pd"]) / np.array(self.lti["ctc"])).tolist()

    @property
    def nonlinear_ratio(self) -> list[float] | None:
        pd, ctc = self.nonlinear.get("pd"), self.nonlinear.get("ctc")
        if pd is None or ctc is None:
            return None
        return (np.array(pd) / np.array(ctc)).tolist()

    def as_dict(self) -> dict:
        r = self.reading
        return {"reading": r.key, "run": r.run, "kind": r.kind, "label": r.label,
                "kinematically_consistent": r.consistent, "duration": self.duration,
                "qd_factor": self.qd_factor, "qdd_factor": self.qdd_factor, "fed_factor": self.fed_factor,
                "torque_ratio": self.torque_ratio, "violations": self.violations, "jeff_max": self.jeff_max,
                "lti": {**self.lti, "pd_over_ctc": self.lti_ratio},
                "nonlinear": {**self.nonlinear, "pd_over_ctc": self.nonlinear_ratio,
                              "saturated_share": self.nonlinear_saturated, "problems": self.nonlinear_problem},
                "reproduces": reproduces(self)}


def _peaks(traj) -> tuple[np.ndarray, np.ndarray]:
    return np.max(np.abs(traj.qd), axis=0), np.max(np.abs(traj.qdd), axis=0)


def run_reading(reading: Reading, model, dyn, program, nominal: Trajectory | None = None,
                plants=("lti", "nonlinear")) -> ReadingResult:
    """Sample, check and simulate one reading (PD and CTC on each plant)."""
    if model.lowest_natural_frequency is None:
        raise SimulationError(f"{model.source}: [structure] lowest_natural_frequency is needed for the gains")
    nominal = nominal if nominal is not None else sample(program, model.joint_names, "nominal")
    traj = reading_reference(reading, program, model.joint_names)
    nqd, nqdd = _peaks(nominal)
    qd, qdd = _peaks(traj)
    with np.errstate(divide="ignore", invalid="ignore"):
        fq, fqq = (qd / nqd).tolist(), (qdd / nqdd).tolist()
    rated = [j.actuator.rated_torque for j in model.joints]
    peak = np.max(np.abs(motor_torque(traj, model, dyn)), axis=0)
    rows = tune(dyn.effective_inertia(traj.q), traj.t, model.joint_names, model.lowest_natural_frequency)
    kp, kd = [r.kp for r in rows], [r.kd for r in rows]
    jmax = tuple(r.jeff_max for r in rows)
    res = ReadingResult(reading, traj.duration, fq if reading.consistent else None,
                        fqq if reading.consistent else None, 1.0 if reading.consistent else reading.factor,
                        [None if r is None else float(p / r) for p, r in zip(peak, rated)],
                        [str(v) for v in check_limits(traj, model, dyn)], list(jmax))
    eng = engine_for(dyn)
    A, wd = traj.scenario.A, traj.scenario.omega_d
    if reading.kind == "signal":          # PD on the nominal reference, eq. (3) on the scaled one
        track = dataclasses.replace(nominal, scenario=traj.scenario)
        for key, ff in (("pd", 0), ("ctc", 1)):
            run = lti_run(model, dyn, track, kp, kd, ff, jmax, A if ff else 0.0, wd if ff else 0.0,
                          load_reference=traj)
            res.lti[key] = run.max_abs_error.tolist()
        return res
    for plant in plants:
        for key, ff in (("pd", Feedforward.NONE), ("ctc", Feedforward.LOAD_TORQUE)):
            if plant == "lti":
                opt = SimOptions(plant=Plant.LTI, jeff=tuple(jmax), amplitude=A if ff else 0.0, omega_d=wd if ff else 0.0)
                res.lti[key] = eng.run(traj, kp, kd, ff, opt).max_abs_error.tolist()
                continue
            opt = SimOptions(plant=Plant.NONLINEAR, continuous=False, amplitude=A, omega_d=wd, saturation=True)
            try:
                run = eng.run(traj, kp, kd, ff, opt)
            except SimulationError as exc:
                res.nonlinear[key] = None
                res.nonlinear_problem[key] = str(exc)
                continue
            res.nonlinear[key] = run.max_abs_error.tolist()
            sat = np.asarray(run.saturation, dtype=np.int64)
            res.nonlinear_saturated[key] = [float(np.mean((sat >> k) & 1)) for k in range(model.n)]
    return res


def readings_table(model, dyn, program, readings=READINGS, plants=("lti", "nonlinear"),
                   progress=None) -> list[ReadingResult]:
    """Every reading's row (:class:`ReadingResult`), factors against the nominal motion."""
    nominal = sample(program, model.joint_names, "nominal")
    out = []
    for i, r in enumerate(readings):
        if progress:
            progress(f"reading {i + 1}/{len(readings)}: {r.label}")
        out.append(run_reading(r, model, dyn, program, nominal, plants))
    return out


def reproduces(res: ReadingResult) -> str:
    """``"yes"``: PD / CTC >= :data:`MARKED_RATIO` on every joint of the LTI plant (the paper's);
    ``"partly"``: on some joints; ``"no"``: on none.  An inconsistent reading says so."""
    ratio = res.lti_ratio
    hits = sum(x >= MARKED_RATIO for x in ratio)
    verdict = "yes" if hits == len(ratio) else "partly" if hits else "no"
    return verdict if res.reading.consistent else f"{verdict} (kinematically inconsistent)"


def _cells(values, fmt: str = ".3g") -> str:
    if values is None:
        return "-"
    return " ".join("-" if v is None or not math.isfinite(v) else f"{v:{fmt}}" for v in values)


def markdown_section(results: list[ReadingResult], model, command: str = "sdt-gen readings") -> str:
    """The table and the verdict per figure as Markdown (a section a report can include)."""
    names = ", ".join(model.joint_names)
    lines = ["## The scaled runs: every reading of \"x20\" and \"x50\"", "",
             f"Measured by `{command}`. Per joint ({names}): achieved peak factors against the nominal "
             "motion, peak motor torque of eq. (2) along the reference over the rating, and PD / CTC "
             "max-error ratio (> 1: computed torque better) on the paper's LTI plant and on the nonlinear "
             "plant (saturated at the ratings). Gains retuned on each reading's motion; A = 0.125, "
             "omega_D = 100 rad/s.", "",
             "| reading | qd factor | qdd factor | torque / rating | PD/CTC, LTI | PD/CTC, nonlinear | "
             "shows the figure's claim |",
             "|---|---|---|---|---|---|---|"]
    for res in results:
        r = res.reading
        if r.consistent:
            fq, fqq = _cells(res.qd_factor), _cells(res.qdd_factor)
        else:
            fq = f"- (qd fed x{res.fed_factor:g})" if r.on == "qd" else "-"
            fqq = f"- (qdd fed x{res.fed_factor:g})" if r.on == "qdd" else "-"
        nl = res.nonlinear_ratio
        nl_text = _cells(nl) if nl is not None else "diverged" if res.nonlinear else "not run (LTI only)"
        sat = max((max(v) for v in res.nonlinear_saturated.values()), default=0.0)
        if nl is not None and sat > 0:
            nl_text += f" (saturated up to {100 * sat:.0f} %)"
        lines.append(f"| {r.label} | {fq} | {fqq} | {_cells(res.torque_ratio, '.2f')} | {_cells(res.lti_ratio)} | "
                     f"{nl_text} | {reproduces(res)} |")
    lines.append("")
    for run, (fig, says) in PAPER_CLAIMS.items():
        rows = [res for res in results if res.reading.run == run]
        if not rows:
            continue
        parts = []
        for verdict in ("yes", "partly"):
            picked = [res for res in rows if reproduces(res).split(" ")[0] == verdict]
            if picked:
                parts.append(f"{'on every joint' if verdict == 'yes' else 'on some joints'}: " + "; ".join(
                    f"{res.reading.label}{'' if res.reading.consistent else ' (inconsistent)'}"
                    + ("" if verdict == "yes" else " (" + ", ".join(
                        f"{name} {x:.3g}" for name, x in zip(model.joint_names, res.lti_ratio)
                        if x >= MARKED_RATIO) + ")") for res in picked))
        lines.append(f"- {fig} (the paper: {says}). PD / CTC >= {MARKED_RATIO:g}, LTI plant, "
                     + ("; ".join(parts) if parts else "on no joint in any reading") + ".")
    return "\n".join(lines) + "\n"
