"""Feasibility of a sampled motion: joint limits and the motors' ratings along it."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sdt_sym.model.motion import Trajectory

__all__ = ["FeasibilityError", "Margin", "SegmentedTrajectory", "Stretched", "Violation", "check_limits", "margins",
           "motor_series", "offending_samples", "program_planner", "stretch_until_feasible"]


@dataclass(frozen=True)
class Violation:
    """One joint exceeding a limit or a rating during a motion."""

    joint: str
    kind: str            # "qd_max", "qdd_max", "rated_speed", "rated_torque"
    time: float          # first time it happens, s
    peak: float          # worst value over the motion
    limit: float
    unit: str

    def __str__(self) -> str:
        what = {"qd_max": "joint speed", "qdd_max": "joint acceleration",
                "rated_speed": "motor speed", "rated_torque": "motor torque"}[self.kind]
        return (f"joint '{self.joint}': {what} reaches {self.peak:.4g} {self.unit} (first above the limit at "
                f"t = {self.time:.3f} s), above the {self.kind.replace('_', ' ')} {self.limit:.4g} {self.unit}")


def check_limits(traj: Trajectory, model, dynamics) -> list[Violation]:
    """Joint speed and acceleration against the model's qd_max and qdd_max, and
    motor speed ``|r qd|`` and torque against the actuator ratings.

    The motor torque needed is eq. (2) without friction,
    ``tau_m = J_m r qdd + tau / r`` = ``J_eff qdd_m + T^_L`` (eq. 3), with tau from the
    inverse dynamics of the generated model.
    """
    out = []
    tau = dynamics.inverse_dynamics(traj.q, traj.qd, traj.qdd)
    for k, j in enumerate(model.joints):
        r, act = j.actuator.gear_ratio, j.actuator
        series = [("qd_max", np.abs(traj.qd[:, k]), j.qd_max, f"{j.unit}/s"),
                  ("qdd_max", np.abs(traj.qdd[:, k]), j.qdd_max, f"{j.unit}/s^2"),
                  ("rated_speed", np.abs(r * traj.qd[:, k]), act.rated_speed, "rad/s"),
                  ("rated_torque", np.abs(act.rotor_inertia * r * traj.qdd[:, k] + tau[:, k] / r),
                   act.rated_torque, "N m")]
        for kind, x, limit, unit in series:
            if limit is None:
                continue
            over = np.nonzero(x > limit * (1 + 1e-9))[0]
            if over.size:
                out.append(Violation(j.name, kind, float(traj.t[over[0]]), float(x.max()), float(limit), unit))
    return out


# ----------------------------------------------------------------------------- margins and time stretching
#: The ratings and limits a margin is computed for, with their unit and how they scale when a
#: segment runs s times slower (pure time scaling: qd / s, qdd / s^2).
KINDS = ("qd_max", "qdd_max", "rated_speed", "rated_torque")


@dataclass(frozen=True)
class Margin:
    """The worst value of one joint's speed, acceleration, motor speed or motor torque over a motion,
    against its limit or rating: the ``load``, peak / limit (feasible when <= 1), and the ``margin``,
    what is left, 1 - load (0 at the limit, negative beyond it), as everywhere in sdt-sym."""

    joint: str
    kind: str
    peak: float
    limit: float
    time: float          # when the peak happens, s
    unit: str

    @property
    def load(self) -> float:
        """peak / limit: 1 at the limit or rating."""
        return self.peak / self.limit

    @property
    def margin(self) -> float:
        """1 - load: what is left of the limit or rating (0 at it)."""
        return 1 - self.load

    def __str__(self) -> str:
        return (f"joint '{self.joint}' {self.kind}: peak {self.peak:.4g} {self.unit} at t = {self.time:.3f} s, "
                f"{100 * self.load:.1f} % of {self.limit:.4g} {self.unit}")


class FeasibilityError(ValueError):
    """A motion that no time stretch makes feasible: one line naming the file, the segment and the field."""


def motor_series(traj, model, dynamics) -> dict[str, np.ndarray]:
    """Along ``traj`` (K samples, n joints), each (K, n):

    * ``tau_m``: motor torque by eq. (2) without friction, ``J_m r qdd + tau / r``, tau from the
      generated inverse dynamics;
    * ``tau_m_static``: its part that time scaling leaves alone, the gravity torque ``g(q) / r``;
    * ``speed``: motor speed ``r qd``.
    """
    r = np.array([j.actuator.gear_ratio for j in model.joints], dtype=float)
    jm = np.array([j.actuator.rotor_inertia for j in model.joints], dtype=float)
    tau = np.atleast_2d(dynamics.inverse_dynamics(traj.q, traj.qd, traj.qdd))
    g = np.atleast_2d(dynamics.gravity_torques(traj.q))
    return {"tau_m": jm * r * traj.qdd + tau / r, "tau_m_static": g / r, "speed": r * traj.qd}


def _limits(model) -> dict[str, list]:
    return {"qd_max": [j.qd_max for j in model.joints], "qdd_max": [j.qdd_max for j in model.joints],
            "rated_speed": [j.actuator.rated_speed for j in model.joints],
            "rated_torque": [j.actuator.rated_torque for j in model.joints]}


def _series(traj, model, series) -> dict[str, np.ndarray]:
    return {"qd_max": np.abs(traj.qd), "qdd_max": np.abs(traj.qdd), "rated_speed": np.abs(series["speed"]),
            "rated_torque": np.abs(series["tau_m"])}


def margins(traj, model, dynamics) -> list[Margin]:
    """Per joint and per limit or rating the model gives (``qd_max``, ``qdd_max``, ``rated_speed``,
    ``rated_torque``): the peak along ``traj``, when it happens, and its load (peak / limit)."""
    series = _series(traj, model, motor_series(traj, model, dynamics))
    limits = _limits(model)
    units = {"qd_max": lambda j: f"{j.unit}/s", "qdd_max": lambda j: f"{j.unit}/s^2",
             "rated_speed": lambda j: "rad/s", "rated_torque": lambda j: "N m"}
    out = []
    for k, j in enumerate(model.joints):
        for kind in KINDS:
            limit = limits[kind][k]
            if limit is None:
                continue
            x = series[kind][:, k]
            i = int(np.argmax(x))
            out.append(Margin(j.name, kind, float(x[i]), float(limit), float(traj.t[i]), units[kind](j)))
    return out


def _needed_factor(traj, model, series, span: slice):
    """The least time factor s >= 1 by which the samples in ``span`` (a slice) must be slowed down (pure time
    scaling) to meet every limit and rating, with the (joint, field) that needs it most; ``inf``
    with the field when the part time scaling leaves alone (the gravity torque) is over a rating."""
    limits = _limits(model)
    worst = (1.0, ("", "limits"))
    tol = 1 + 1e-9
    for k, j in enumerate(model.joints):
        for kind in KINDS:
            limit = limits[kind][k]
            if limit is None:
                continue
            if kind == "rated_torque":
                static = series["tau_m_static"][span, k]
                dyn = series["tau_m"][span, k] - static
                if np.any(np.abs(static) > limit * tol):
                    i = int(np.argmax(np.abs(static)))
                    return math.inf, (j.name, kind, float(np.abs(static)[i]), float(limit))
                # |dyn / s^2 + static| <= limit  <=>  s^2 >= dyn / (limit - static) where dyn > 0,
                # s^2 >= -dyn / (limit + static) where dyn < 0
                room = np.where(dyn > 0, limit - static, limit + static)
                push = np.abs(dyn) > 1e-12 * limit
                if np.any(push & (room <= 0)):
                    i = int(np.argmax(np.where(push, np.abs(static), -1.0)))
                    return math.inf, (j.name, kind, float(np.abs(static)[i]), float(limit))
                need = np.abs(dyn[push]) / room[push]
                s = math.sqrt(float(need.max())) if need.size else 0.0
            else:
                x = np.abs({"qd_max": traj.qd[span, k], "qdd_max": traj.qdd[span, k],
                            "rated_speed": series["speed"][span, k]}[kind])
                ratio = float(x.max()) / limit if x.size else 0.0
                s = math.sqrt(ratio) if kind == "qdd_max" else ratio
            if s > worst[0]:
                worst = (s, (j.name, kind))
    return worst


@dataclass(frozen=True)
class Stretched:
    """The result of :func:`stretch_until_feasible`: the motion, the factor of every stretched
    segment, the margins along it and how many times the planner ran."""

    traj: object
    stretch: dict
    margins: list
    plans: int


def offending_samples(traj, model, series) -> np.ndarray:
    """Mask of the samples where some limit or rating is exceeded."""
    limits = _limits(model)
    bad = np.zeros(len(traj.t), dtype=bool)
    for kind, x in _series(traj, model, series).items():
        for k, limit in enumerate(limits[kind]):
            if limit is not None:
                bad |= x[:, k] > limit * (1 + 1e-9)
    return bad


def stretch_until_feasible(plan, model, dynamics, source: str = "motion", max_factor: float = 100.0,
                           max_rounds: int = 8) -> Stretched:
    """Slow down the segments of a motion, each by its own time factor, until every joint limit and
    motor rating holds.

    ``plan(stretch)`` returns the motion planned with ``stretch`` = {segment index: factor >= 1},
    with ``.t``, ``.q``, ``.qd``, ``.qdd`` and ``.segments`` = [(index, name, t_start, t_end, kind)].
    A motion that is feasible as planned comes back unchanged (``stretch == {}``).

    Each round finds the samples over a limit, and for every segment holding some of them the
    factor a pure time scaling would need (speeds scale by 1/s, accelerations and the dynamic part
    of the torque by 1/s^2; the gravity torque does not shrink), multiplies that segment's factor by
    it, and plans again; at most ``max_rounds`` rounds.  Raises :class:`FeasibilityError`, one line
    naming ``source``, the segment (its place in ``.segments``, from 1, and its name) and the field,
    when a segment's gravity torque alone is over a rating, when the factor would pass
    ``max_factor``, or when the rounds run out.
    """
    if not (math.isfinite(max_factor) and max_factor >= 1):
        raise ValueError(f"max_factor must be a finite number >= 1, not {max_factor!r}")
    stretch: dict = {}
    for rounds in range(max_rounds + 1):
        traj = plan(dict(stretch))
        series = motor_series(traj, model, dynamics)
        bad = offending_samples(traj, model, series)
        if not bad.any():
            return Stretched(traj, stretch, margins(traj, model, dynamics), rounds + 1)
        if rounds == max_rounds:
            break
        t = np.asarray(traj.t)
        tol = 1e-9 * max(1.0, float(t[-1]))
        changed = False
        for number, (index, name, t0, t1, _kind) in enumerate(traj.segments, 1):
            inside = slice(int(np.searchsorted(t, t0 - tol, "left")), int(np.searchsorted(t, t1 + tol, "right")))
            if not bad[inside].any():
                continue
            s, field = _needed_factor(traj, model, series, inside)
            where = f"{source}: segment {number} '{name}'"
            if math.isinf(s):
                joint, kind, static, limit = field
                raise FeasibilityError(f"{where}: joint '{joint}' {kind}: the gravity torque alone reaches "
                                       f"{static:.4g} N m at the motor, over the rating {limit:.4g} N m; no "
                                       "slower timing can make this segment feasible")
            total = stretch.get(index, 1.0) * max(s, 1.0) * (1 + 1e-6)
            if total > max_factor:
                raise FeasibilityError(f"{where}: joint '{field[0]}' {field[1]}: needs the segment "
                                       f"{total:.4g} times slower, more than the {max_factor:g} allowed")
            stretch[index] = total
            changed = True
        if not changed:                # over a limit outside every segment: nothing to stretch
            i = int(np.argmax(bad))
            raise FeasibilityError(f"{source}: t = {t[i]:.3f} s: a limit is exceeded outside every segment")
    worst = max(margins(traj, model, dynamics), key=lambda m: m.load)
    seg = next(((k, s) for k, s in enumerate(traj.segments, 1) if s[2] <= worst.time <= s[3]), None)
    where = f"segment {seg[0]} '{seg[1][1]}'" if seg else f"t = {worst.time:.3f} s"
    raise FeasibilityError(f"{source}: {where}: joint '{worst.joint}' {worst.kind}: still "
                           f"{100 * worst.load:.1f} % of the rating after {max_rounds} rounds of stretching")


@dataclass(frozen=True)
class SegmentedTrajectory(Trajectory):
    """A :class:`Trajectory` with its segments, ``(index, name, t_start, t_end, kind)``."""

    segments: tuple = ()


def program_planner(program, joint_names: tuple[str, ...], scenario="nominal", period: float | None = None):
    """A planner ``plan(stretch) -> SegmentedTrajectory`` for a joint-space motion program.

    Its segments are the moves of every joint, numbered from 0 in the order of the joints of
    ``joint_names`` and then of their segments, named ``"<joint> <k>"`` (k from 1).  A factor s
    divides the move's qd_max by s, qdd_max by s^2 and jerk_max by s^3: the same profile s times
    slower (its delay and dwell stay), which shifts that joint's later segments.
    """
    from dataclasses import replace

    from sdt_sym.model.motion import JointProgram, sample

    by_name = {jp.name: jp for jp in program.joints}
    order = [(name, k) for name in joint_names for k in range(len(by_name[name].segments) if name in by_name else 0)]

    def plan(stretch: dict) -> SegmentedTrajectory:
        for index, s in stretch.items():
            if not (isinstance(index, int) and 0 <= index < len(order)):
                raise ValueError(f"{program.source or program.name}: no segment {index!r} to stretch")
            if isinstance(s, bool) or not isinstance(s, (int, float)) or not (math.isfinite(s) and s >= 1):
                raise ValueError(f"{program.source or program.name}: segment {index + 1}: stretch factor must be "
                                 f"a finite number >= 1, not {s!r}")
        joints = []
        for jp in program.joints:
            segs = list(jp.segments)
            for index, s in stretch.items():
                name, k = order[index]
                if name == jp.name:
                    seg = segs[k]
                    segs[k] = replace(seg, qd_max=seg.qd_max / s, qdd_max=seg.qdd_max / s**2,
                                      jerk_max=None if seg.jerk_max is None else seg.jerk_max / s**3)
            joints.append(replace(jp, segments=tuple(segs)))
        traj = sample(replace(program, joints=tuple(joints)), joint_names, scenario, period)
        spans = {(name, k): span for name, sp in zip(joint_names, traj.segment_times) for k, span in enumerate(sp)}
        segments = tuple((i, f"{name} {k + 1}", *spans[(name, k)], "move") for i, (name, k) in enumerate(order))
        fields = {f: getattr(traj, f) for f in traj.__dataclass_fields__}
        return SegmentedTrajectory(**fields, segments=segments)

    return plan
