"""Identifying a model's inertial and drive parameters from a logged motion (``sdt-gen identify``).

The torques of a serial chain are linear in its inertial parameters (Atkeson, An and
Hollerbach 1986):  ``tau = Y(q, qd, qdd) pi``.  ``pi`` holds per link, in Pinocchio's order
(:data:`LINK_PARAMETERS`), the mass m, the first moment m c and the inertia tensor about the
origin of the link's frame (the frame of the model file's ``com`` and ``inertia``), and then per
joint (:data:`JOINT_PARAMETERS`) the rotor inertia J_m, the viscous friction B and a Coulomb
friction F_c, all motor side, as the nonlinear plant's equation has them:

    (D + diag(J_m r^2)) qdd + tau_v + g + diag(B r^2) qd + diag(r F_c) sign(qd) = r tau_m

(F_c is not part of the model file: it is identified and reported, not written.)

Only some combinations of ``pi`` act on the torques: the base parameters ``beta = B pi``
(Gautier and Khalil 1990; :class:`BaseParameters`).  :func:`identify` fits them to a log
(:func:`read_log`, format in docs/identify.md):

1. **Signals.**  Positions (and given rates, accelerations) and torques pass through the same
   zero-phase Butterworth low-pass filter (``scipy.signal.filtfilt``, order 4 run forward and
   back, cut-off :data:`DEFAULT_CUTOFF`), so that the two sides of the equation see the same
   band; rates and accelerations not in the log are the central differences of the filtered
   positions.  The filter's transients (:data:`EDGE_PERIODS` cut-off periods at either end) are dropped and the rows decimated to about two samples per
   cut-off period (Gautier's parallel filtering and decimation), which leaves residuals close to
   white so that the standard deviations below mean what they say.
2. **Hold-out.**  The last :data:`DEFAULT_HOLDOUT` of the rows are not fitted; the torque
   prediction error is reported on them.
3. **Least squares.**  Ordinary least squares on the base parameters, with
   ``cov = s^2 (Y_b^T Y_b)^-1``; then weighted least squares with each joint's rows weighted by
   the inverse of its residual standard deviation from the first fit (Gautier 1997).
4. **Physically consistent fit.**  Full parameters with every link's pseudo-inertia
   ``J = [[Sigma, m c], [m c^T, m]]`` (``Sigma = tr(I)/2 E - I``) positive definite, which is
   exactly a positive mass, an inertia about the centre of mass that is positive definite and
   meets the triangle inequalities (Wensing, Kim and Slotine 2017), and J_m, B, F_c >= 0.
   Each J is written in the log-Cholesky parameterisation of Rucker and Wensing (2022),
   ``J = U U^T`` with ``U = e^alpha [[e^d1, s12, s13, t1], [0, e^d2, s23, t2], [0, 0, e^d3, t3],
   [0, 0, 0, 1]]``: every real vector is a consistent body, so the fit is an unconstrained
   smooth problem (bounds for the drive parameters only), solved by IPOPT through CasADi (a
   dependency already).  We chose it over a semidefinite program because it needs no SDP
   solver beside IPOPT, and its result is consistent by construction rather than up to a
   solver's tolerance.  The objective is the weighted least-squares cost of the base
   parameters plus, with the weight of one torque sample, the entropic (Bregman) divergence of
   each J from the input model's (Lee, Wensing and Park 2020) and a squared relative deviation
   of the drive parameters from the input's: the data decide every base parameter, the input
   model the combinations the data cannot see.

The result (:class:`Identification`) holds per base parameter the estimates and standard
deviations, the held-out prediction errors and the full, consistent parameters as a
:class:`~sdt_sym.model.robot.RobotModel` (:meth:`Identification.identified_model`);
:func:`write_identified` puts them into the model file's text, keeping its comments and layout.
"""
from __future__ import annotations

import csv
import dataclasses
import io
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from sdt_sym.model.io import read_limited
from sdt_sym.model.reader import InputError, ModelError
from sdt_sym.model.robot import RobotModel, parse_model, parse_toml
from sdt_sym.model.kinematics import inertia_about, inertia_about_com
from sdt_sym.version import require

__all__ = ["BaseParameters", "DEFAULT_CUTOFF", "DEFAULT_HOLDOUT", "Identification", "IdentificationError",
           "JOINT_PARAMETERS", "LINK_PARAMETERS", "LogData", "MAX_LOG_BYTES", "closed_loop_log",
           "consistency_problems", "full_parameters", "identify", "log_csv", "model_with", "parameter_names",
           "parameter_unit", "prepare", "pseudo_inertia", "read_log", "write_identified"]

#: A link's inertial parameters in the regressor, in Pinocchio's order, about the origin of the link frame
#: (:data:`sdt_sym.codegen.regressor.LINK_PARAMETERS`).
LINK_PARAMETERS = ("m", "mx", "my", "mz", "Ixx", "Ixy", "Iyy", "Ixz", "Iyz", "Izz")
#: A joint's drive parameters after the links' (motor side): rotor inertia, viscous and Coulomb friction
#: (:data:`sdt_sym.codegen.regressor.DRIVE_PARAMETERS`).
JOINT_PARAMETERS = ("Jm", "B", "Fc")
#: Their units (a revolute joint; for a prismatic joint m becomes the length unit as usual).
PARAMETER_UNITS = {"m": "kg", "mx": "kg m", "my": "kg m", "mz": "kg m", "Ixx": "kg m^2", "Ixy": "kg m^2",
                   "Iyy": "kg m^2", "Ixz": "kg m^2", "Iyz": "kg m^2", "Izz": "kg m^2", "Jm": "kg m^2",
                   "B": "N m s/rad", "Fc": "N m"}


def parameter_unit(name: str) -> str:
    """The unit of a standard parameter (``Izz_yaw``) or of a base parameter named after one (``b4_Iyy_yaw``)."""
    parts = name.split("_")
    if parts[0] not in PARAMETER_UNITS and len(parts) > 1:
        parts = parts[1:]
    return PARAMETER_UNITS.get(parts[0], "")

#: Default cut-off of the zero-phase low-pass filter [Hz].
DEFAULT_CUTOFF = 10.0
#: Default share of the rows (the last ones) held out of the fit for the prediction error.
DEFAULT_HOLDOUT = 0.2
#: Largest log file read [bytes]: about 6 s and 0.3 GB to read; at 1 kHz the SDT's log (9 columns at full
#: precision) takes 0.18 MB a second, so this is about 6 minutes (decimate a longer log first).
MAX_LOG_BYTES = 64 * 1024 * 1024
#: Sampling steps may differ from the log's median step by this share at most (the filter needs a constant rate).
STEP_TOLERANCE = 0.01
#: The filter's transient: this many cut-off periods at each end of the log are padded (odd extension) and
#: then dropped (at 10 Hz, 1 s of either end).
EDGE_PERIODS = 10
#: Largest magnitude of a number in a log (s, rad, m, N m and their rates): beyond it the dynamics overflow.
MAX_VALUE = 1e9
#: The rows kept are decimated further if their base regressor would hold more numbers than this (160 MB).
MAX_REGRESSOR_ENTRIES = 20_000_000
#: At most this many problems of a log are listed.
MAX_PROBLEMS = 20
#: A joint whose filtered rate has an RMS below this over the fitted rows [rad/s, or m/s] does not move: its
#: Coulomb column would be the sign of noise, and its parameters are not excited.
REST_RATE = 1e-3
#: Condition number of the column-scaled base regressor beyond which the excitation is refused.
MAX_CONDITION = 1e8


class IdentificationError(InputError):
    """A log that cannot be identified from, or a fit that failed; one line per problem."""


# --------------------------------------------------------------------------- parameters and regressor
def parameter_names(model: RobotModel) -> list[str]:
    """Names of the entries of ``pi``: ``<parameter>_<joint>`` (``Izz_yaw``, ``Jm_yaw``), as the generated
    code's manifest has them (:func:`sdt_sym.codegen.regressor.parameter_names`)."""
    return ([f"{p}_{j.name}" for j in model.joints for p in LINK_PARAMETERS]
            + [f"{p}_{j.name}" for j in model.joints for p in JOINT_PARAMETERS])


def full_parameters(model: RobotModel, coulomb=None) -> np.ndarray:
    """``pi`` of a model: per link (:data:`LINK_PARAMETERS`, about the link frame's origin), then per
    joint J_m, B and F_c (``coulomb``, default 0: the model file has none)."""
    out = []
    for j in model.joints:
        m, c = j.link.mass, list(j.link.com)
        I = inertia_about(m, c, [list(r) for r in j.link.inertia])
        out += [m, m * c[0], m * c[1], m * c[2], I[0][0], I[0][1], I[1][1], I[0][2], I[1][2], I[2][2]]
    fc = np.zeros(model.n) if coulomb is None else np.asarray(coulomb, dtype=float)
    for k, j in enumerate(model.joints):
        out += [j.actuator.rotor_inertia, j.actuator.viscous_friction, float(fc[k])]
    return np.array(out, dtype=float)


@dataclass(frozen=True)
class BaseParameters:
    """The base parameters ``beta = matrix @ pi`` of a model, as its generated code records them
    (``manifest.json`` ``base_parameters``): ``indices`` the entries of ``pi`` whose columns form the
    base regressor, ``matrix`` P, ``names`` and ``groupings`` (each as a sum of entries of ``pi``)."""

    indices: tuple[int, ...]
    matrix: np.ndarray                   # (r, 13 n)
    names: tuple[str, ...]
    groupings: tuple[str, ...]

    @property
    def count(self) -> int:
        return len(self.indices)

    @classmethod
    def of(cls, model: RobotModel, dyn) -> BaseParameters:
        """Those of a model's loaded generated dynamics (:func:`sdt_sym.control.generated.dynamics_for`)."""
        rec = dyn.manifest.get("base_parameters")
        if rec is None or getattr(dyn, "base_combination", None) is None:
            raise IdentificationError([f"{dyn.directory}: the generated code has no base parameters; "
                                       f"regenerate it (sdt-gen --model {model.name})"])
        names = parameter_names(model)
        if tuple(dyn.parameter_names) != tuple(names):
            raise IdentificationError([f"{dyn.directory}: the generated code's parameters are not the model's; "
                                       f"regenerate it (sdt-gen --model {model.name})"])
        index = {nm: i for i, nm in enumerate(names)}
        return cls(tuple(index[x] for x in rec["independent"]), np.array(dyn.base_combination, dtype=float),
                   tuple(dyn.base_parameter_names), tuple(rec["expressions"]))


# --------------------------------------------------------------------------- the log
@dataclass(frozen=True)
class LogData:
    """A checked log: times (K,), positions (K, n), optional rates and accelerations, motor-side
    torques (K, n) and whether the file gave motor torques (``motor``; else joint torques tau, and
    ``tau`` here holds tau / r)."""

    source: str
    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray | None
    qdd: np.ndarray | None
    tau: np.ndarray
    motor: bool
    columns: tuple[str, ...] = ()

    @property
    def period(self) -> float:
        return float(np.median(np.diff(self.t)))


def _columns(model: RobotModel):
    names = model.joint_names
    return {"q": [f"q_{j}" for j in names], "qd": [f"qd_{j}" for j in names],
            "qdd": [f"qdd_{j}" for j in names], "tau": [f"tau_{j}" for j in names],
            "tau_m": [f"tau_m_{j}" for j in names]}


def read_log(path: str | Path, model: RobotModel, display: str | None = None) -> LogData:
    """Read and check a log CSV (docs/identify.md): a header row of column names, then one row per
    sample; lines starting with ``#`` are comments.  Raises :class:`IdentificationError` with one
    line per problem naming the file, the row (the file's line number) and the column."""
    display = display or str(path)
    try:
        raw = read_limited(path, display, "log", MAX_LOG_BYTES)
    except ModelError as exc:
        raise IdentificationError(exc.problems) from None
    try:
        text = raw.decode("utf-8-sig")                 # a spreadsheet's byte-order mark is not part of the header
    except UnicodeDecodeError as exc:
        raise IdentificationError([f"{display}: not UTF-8 text ({exc.reason} at byte {exc.start})"]) from None
    problems: list[str] = []

    def err(msg: str) -> None:
        problems.append(f"{display}: {msg}")

    lines = [(i + 1, line) for i, line in enumerate(text.splitlines()) if line.strip() and
             not line.lstrip().startswith("#")]
    if not lines:
        raise IdentificationError([f"{display}: no header row; the log needs a header of column names "
                                   f"(t, q_<joint>, tau_<joint> or tau_m_<joint>)"])
    head_line, head = lines[0]
    header = [h.strip() for h in next(csv.reader([head]))]
    index: dict[str, int] = {}
    for c, h in enumerate(header):
        if h in index:
            err(f"row {head_line}, column {c + 1}: column '{h[:40]}' appears twice")
        index.setdefault(h, c)
    cols = _columns(model)
    need = ["t"] + cols["q"]
    torque = "tau" if all(c in index for c in cols["tau"]) else "tau_m" if all(c in index for c in cols["tau_m"]) \
        else None
    if torque is None:
        partial = "tau_m" if any(c in index for c in cols["tau_m"]) else "tau"
        need += cols[partial]
    for group in ("qd", "qdd"):
        if any(c in index for c in cols[group]):
            need += cols[group]
    import difflib

    for c in need:
        if c not in index:
            near = difflib.get_close_matches(c, [h for h in header if h not in need], n=1)
            hint = f" (did you mean to name '{near[0][:40]}' so?)" if near else ""
            err(f"row {head_line}: column '{c}' is missing{hint}; the log needs t, q_<joint> for every joint and "
                f"tau_<joint> (joint torque) or tau_m_<joint> (motor torque) for every joint")
    if problems:
        raise IdentificationError(problems)
    if torque is not None:
        need += cols[torque]
    wanted = [(c, index[c]) for c in need]
    K = len(lines) - 1
    data = np.empty((K, len(wanted)))
    rows = np.empty(K, dtype=np.int64)
    for r, (line_no, line) in enumerate(lines[1:]):
        rows[r] = line_no
        fields = next(csv.reader([line]))
        if len(fields) != len(header):
            err(f"row {line_no}: {len(fields)} fields, the header has {len(header)}")
            data[r] = np.nan
            if len(problems) >= MAX_PROBLEMS:
                break
            continue
        for a, (name, c) in enumerate(wanted):
            cell = fields[c].strip()
            try:
                x = float(cell)
            except ValueError:
                err(f"row {line_no}, column '{name}': {cell[:40]!r} is not a number")
                x = math.nan
            else:
                if not math.isfinite(x):
                    err(f"row {line_no}, column '{name}': {cell[:40]} is not a finite number")
                elif abs(x) > MAX_VALUE:
                    err(f"row {line_no}, column '{name}': {x:.6g} is out of range (at most {MAX_VALUE:g} in "
                        f"magnitude)")
            data[r, a] = x
        if len(problems) >= MAX_PROBLEMS:
            break
    if problems:
        raise IdentificationError(problems[:MAX_PROBLEMS] + ([f"{display}: (further problems not listed)"]
                                                              if len(problems) >= MAX_PROBLEMS else []))
    t = data[:, 0]
    steps = np.diff(t)
    bad = np.nonzero(~(steps > 0))[0]
    for i in bad[:MAX_PROBLEMS]:
        err(f"row {rows[i + 1]}, column 't': time {t[i + 1]:.9g} s is not after the previous row's {t[i]:.9g} s")
    if not len(bad) and len(steps):
        h = float(np.median(steps))
        off = np.nonzero(np.abs(steps / h - 1) > STEP_TOLERANCE)[0]
        for i in off[:5]:
            err(f"row {rows[i + 1]}, column 't': step {steps[i]:.6g} s differs from the log's period {h:.6g} s "
                f"by more than {100 * STEP_TOLERANCE:g} % (the filter needs a constant sampling rate: resample the "
                f"log)")
    if problems:
        raise IdentificationError(problems)
    n = model.n
    q = data[:, 1:1 + n]
    a = 1 + n
    qd = qdd = None
    got = [c for c, _ in wanted]
    if cols["qd"][0] in got:
        qd = data[:, a:a + n]
        a += n
    if cols["qdd"][0] in got:
        qdd = data[:, a:a + n]
        a += n
    tau = data[:, a:a + n]
    motor = torque == "tau_m"
    if not motor:                                        # joint torques: the motor side's r tau_m
        tau = tau / np.array([j.actuator.gear_ratio for j in model.joints])
    return LogData(display, t, q, qd, qdd, tau, motor, tuple(got))


def log_csv(log: LogData, model: RobotModel, comments=()) -> str:
    """A log as the CSV :func:`read_log` reads (docs/identify.md): ``#`` comment lines (``comments``, then the
    columns' units), the header, one row per sample; torques on the log's side (``tau_m_`` or ``tau_``)."""
    n = model.n
    units = [j.unit for j in model.joints]
    r = np.array([j.actuator.gear_ratio for j in model.joints])
    tau = log.tau if log.motor else log.tau * r
    kind = "tau_m" if log.motor else "tau"
    cols = ["t"] + [f"q_{j}" for j in model.joint_names]
    blocks = [log.t[:, None], log.q]
    for name, arr in (("qd", log.qd), ("qdd", log.qdd)):
        if arr is not None:
            cols += [f"{name}_{j}" for j in model.joint_names]
            blocks.append(arr)
    cols += [f"{kind}_{j}" for j in model.joint_names]
    blocks.append(tau)
    unit_text = ["t [s]"] + [f"q_{j} [{u}]" for j, u in zip(model.joint_names, units)]
    if log.qd is not None:
        unit_text += [f"qd_{j} [{u}/s]" for j, u in zip(model.joint_names, units)]
    if log.qdd is not None:
        unit_text += [f"qdd_{j} [{u}/s^2]" for j, u in zip(model.joint_names, units)]
    unit_text += ([f"tau_m_{j} [N m, motor side]" for j in model.joint_names] if log.motor else
                  [f"tau_{j} [{'N' if u == 'm' else 'N m'}, joint side]" for j, u in zip(model.joint_names, units)])
    out = io.StringIO()
    for c in comments:
        out.write(f"# {c}\n")
    out.write(f"# model {model.name}; joint angles are the model's joint coordinates; columns: "
              f"{', '.join(unit_text)}\n")
    out.write(",".join(cols) + "\n")
    data = np.hstack(blocks)
    assert data.shape[1] == len(cols) and n == len(model.joint_names)
    np.savetxt(out, data, delimiter=",", fmt="%.17g")
    return out.getvalue()


def closed_loop_log(model: RobotModel, dyn, traj, kp, kd, feedforward, *, plant=None, counts_per_rev: float = 0.0,
                    torque_noise=None, seed: int = 0, saturation: bool = True) -> tuple[LogData, object]:
    """A log of the nonlinear closed loop as a machine would record it, and the engine's run.

    The compiled engine (:mod:`sdt_sym.runtime.engine`) runs ``model``'s generated controller, discrete at
    the reference's period with its torque held, against the nonlinear plant (``plant``: another plant of
    the same joints, e.g. a :class:`~sdt_sym.control.sweep_plant.ParametricPlant` with hidden inertial
    parameters; default the model's own), with the motor encoders quantised to ``counts_per_rev``.  The log
    has per row i the time t_i, the encoder reading of each joint at t_i (whole counts of r q, divided by r;
    exact with ``counts_per_rev`` 0) and the motor torque: the mean of the torques held over the periods
    before and after t_i (the first row: the first period's), plus white Gaussian noise of standard
    deviation ``torque_noise[k]`` N m (motor side, seeded by ``seed``): the noise of a torque measurement."""
    from sdt_sym.model.options import Plant
    from sdt_sym.runtime.engine import SimOptions, engine_for

    opt = SimOptions(plant=Plant.NONLINEAR, continuous=False, load=True, saturation=saturation,
                     counts_per_rev=float(counts_per_rev), plant_model=plant)
    run = engine_for(dyn).run(traj, kp, kd, feedforward, opt)
    n = model.n
    q = np.vstack([traj.q[0], run.q])                                  # the plant at t_0 .. t_K-1
    if counts_per_rev:
        r = np.array([j.actuator.gear_ratio for j in model.joints])
        lsb = 2 * math.pi / (counts_per_rev * r)
        q = np.floor(q / lsb + 0.5) * lsb
    u = run.tau_motor
    tau = np.vstack([u[:1], 0.5 * (u[:-1] + u[1:]), u[-1:]])
    if torque_noise is not None:
        tau = tau + np.random.default_rng(seed).standard_normal(tau.shape) * np.broadcast_to(
            np.asarray(torque_noise, dtype=float), (n,))
    return LogData("closed loop", np.asarray(traj.t, dtype=float), q, None, None, tau, True), run


# --------------------------------------------------------------------------- physical consistency
def pseudo_inertia(pi_link) -> np.ndarray:
    """The 4x4 pseudo-inertia ``[[Sigma, h], [h^T, m]]`` of a link's 10 parameters (``Sigma = tr(I)/2 E - I``)."""
    m, hx, hy, hz, xx, xy, yy, xz, yz, zz = pi_link
    I = np.array([[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]])
    J = np.zeros((4, 4))
    J[:3, :3] = 0.5 * np.trace(I) * np.eye(3) - I
    J[:3, 3] = J[3, :3] = (hx, hy, hz)
    J[3, 3] = m
    return J


def consistency_problems(model: RobotModel) -> list[str]:
    """Why a model's links are not physically consistent (empty if they all are): a mass that is not
    positive, an inertia about the centre of mass that is not positive definite or breaks a triangle
    inequality I_a + I_b > I_c."""
    out = []
    for j in model.joints:
        I = np.array(j.link.inertia)
        if not j.link.mass > 0:
            out.append(f"link of joint '{j.name}': mass {j.link.mass:g} kg is not positive")
            continue
        ev = np.linalg.eigvalsh(0.5 * (I + I.T))
        if ev[0] <= 0:
            out.append(f"link of joint '{j.name}': inertia about the centre of mass is not positive definite "
                       f"(least principal moment {ev[0]:.6g} kg m^2)")
        elif ev[0] + ev[1] <= ev[2]:
            out.append(f"link of joint '{j.name}': principal moments {ev[0]:.6g}, {ev[1]:.6g}, {ev[2]:.6g} kg m^2 "
                       f"break the triangle inequality")
    return out


def _upper_cholesky(J: np.ndarray) -> np.ndarray:
    """Upper-triangular U with ``J = U U^T`` (the exchange of a lower Cholesky factor)."""
    P = np.eye(4)[::-1]
    L = np.linalg.cholesky(P @ J @ P)
    return P @ L @ P


def _log_cholesky(J: np.ndarray) -> np.ndarray:
    """The 10 log-Cholesky coordinates (alpha, d1, d2, d3, s12, s23, s13, t1, t2, t3) of a positive definite J."""
    U = _upper_cholesky(J)
    e = U[3, 3]
    return np.array([math.log(e), math.log(U[0, 0] / e), math.log(U[1, 1] / e), math.log(U[2, 2] / e),
                     U[0, 1] / e, U[1, 2] / e, U[0, 2] / e, U[0, 3] / e, U[1, 3] / e, U[2, 3] / e])


def _prior_pseudo_inertia(j) -> np.ndarray:
    """The input model's J of a link, or (a link without mass or not consistent) that of a small sphere
    at its centre of mass, so that the divergence to it is defined."""
    m, c = j.link.mass, list(j.link.com)
    I = inertia_about(m, c, [list(r) for r in j.link.inertia])
    J = pseudo_inertia([m, m * c[0], m * c[1], m * c[2], I[0][0], I[0][1], I[1][1], I[0][2], I[1][2], I[2][2]])
    if np.linalg.eigvalsh(J)[0] > 1e-12 * max(np.trace(J), 1e-300):
        return J
    m = max(m, 1e-3)
    Ic = 0.4 * m * 0.1 ** 2 * np.eye(3)
    I = inertia_about(m, c, Ic.tolist())
    return pseudo_inertia([m, m * c[0], m * c[1], m * c[2], I[0][0], I[0][1], I[1][1], I[0][2], I[1][2], I[2][2]])


# --------------------------------------------------------------------------- the fit
@dataclass
class Identification:
    """What :func:`identify` found.  Estimates are motor side (the base regressor's); torque errors are
    on the log's side: motor torques [N m] when it gave them (``motor``), else joint torques
    [N m, or N for a prismatic joint]."""

    model: RobotModel
    base: BaseParameters
    ols: np.ndarray
    ols_std: np.ndarray
    wls: np.ndarray
    wls_std: np.ndarray
    physical: np.ndarray                  # B pi of the consistent fit
    pi: np.ndarray                        # its full parameters
    sigma: np.ndarray                     # per joint residual std of the OLS fit (fitted rows)
    holdout_rms: dict[str, np.ndarray]    # "ols", "wls", "physical" -> per joint RMS on held-out rows
    fit_rows: int
    holdout_rows: int
    cutoff: float
    decimation: int
    condition: float
    motor: bool
    source: str = ""
    solver: dict = field(default_factory=dict)

    @property
    def torque_side(self) -> str:
        return "motor side" if self.motor else "joint side"

    def identified_model(self) -> RobotModel:
        """The input model with the consistent fit's masses, centres of mass, inertias about them,
        rotor inertias and viscous friction (F_c is reported only: the model file has none)."""
        return model_with(self.model, self.pi)

    @property
    def coulomb(self) -> np.ndarray:
        n = self.model.n
        return self.pi[10 * n + 2::3].copy()

    def table(self, true: np.ndarray | None = None) -> str:
        """Per base parameter: its grouping's leading entry, OLS, WLS (with standard deviations) and the
        consistent fit; with ``true`` (a beta) also the true value and the WLS error in standard deviations."""
        w = max(len(s) for s in self.base.names)
        head = (f"{'base parameter':{w}s}  {'unit':7s}" + (f"  {'true':>12s}" if true is not None else "")
                + f"  {'OLS':>12s}  {'std':>10s}  {'WLS':>12s}  {'std':>10s}  {'consistent':>12s}"
                + ("  (WLS-true)/std" if true is not None else ""))
        lines = [f"base parameters of {self.model.name} (motor side, tau_m = Y_b pi_b; link parameters in each link's "
                 f"frame, inertias about its origin), standard deviations from the fitted rows' residuals:", head]
        for i, name in enumerate(self.base.names):
            unit = parameter_unit(name)
            cells = f"{name:{w}s}  {unit:7s}"
            if true is not None:
                cells += f"  {true[i]:12.6g}"
            cells += (f"  {self.ols[i]:12.6g}  {self.ols_std[i]:10.3g}  {self.wls[i]:12.6g}  {self.wls_std[i]:10.3g}"
                      f"  {self.physical[i]:12.6g}")
            if true is not None:
                cells += f"  {(self.wls[i] - true[i]) / self.wls_std[i]:+8.2f}"
            lines.append(cells)
        lines.append("")
        lines.append(f"torque prediction error on the held-out rows ({self.holdout_rows} of "
                     f"{self.fit_rows + self.holdout_rows} after decimation by {self.decimation}, {self.torque_side}, "
                     f"filtered at {self.cutoff:g} Hz), RMS per joint [N m]:")
        jw = max(len(x) for x in self.model.joint_names)
        lines.append(f"  {'joint':{jw}s}  {'OLS':>10s}  {'WLS':>10s}  {'consistent':>10s}  {'fit residual std':>16s}")
        for k, name in enumerate(self.model.joint_names):
            lines.append(f"  {name:{jw}s}  {self.holdout_rms['ols'][k]:10.4g}  {self.holdout_rms['wls'][k]:10.4g}  "
                         f"{self.holdout_rms['physical'][k]:10.4g}  {self.sigma[k]:16.4g}")
        fc = self.coulomb
        lines.append("")
        lines.append("Coulomb friction of the consistent fit (motor side, N m; reported, not written to the "
                     "model): " + ", ".join(f"{name} {v:.4g}" for name, v in zip(self.model.joint_names, fc)))
        lines.append("base parameters that group several standard parameters (the rest are one each):")
        for name, g in zip(self.base.names, self.base.groupings):
            if g.partition(" = ")[2].strip() != name.partition("_")[2]:
                lines.append(f"  {g}")
        return "\n".join(lines)

    def to_json(self) -> dict:
        return {"model": self.model.name, "log": self.source, "torque_side": self.torque_side,
                "torque_unit": "N m (N for a prismatic joint's joint torque)",
                "parameters": "motor side, tau_m = Y_b pi_b; links in their own frames, inertias about the frame's "
                              "origin (docs/identification.md)",
                "cutoff_hz": self.cutoff, "decimation": self.decimation, "fit_rows": self.fit_rows,
                "holdout_rows": self.holdout_rows, "condition_number": self.condition,
                "joints": list(self.model.joint_names),
                "base_parameters": [
                    {"name": nm, "grouping": g, "unit": parameter_unit(nm), "ols": float(a),
                     "ols_std": float(b), "wls": float(c), "wls_std": float(d), "consistent": float(e)}
                    for nm, g, a, b, c, d, e in zip(self.base.names, self.base.groupings, self.ols, self.ols_std,
                                                    self.wls, self.wls_std, self.physical)],
                "holdout_rms": {k: [float(x) if np.isfinite(x) else None for x in v]
                                for k, v in self.holdout_rms.items()},
                "fit_residual_std": self.sigma.tolist(), "coulomb_friction": self.coulomb.tolist()}


def model_with(model: RobotModel, pi: np.ndarray) -> RobotModel:
    """``model`` with the links and drives of the full parameters ``pi`` (:func:`full_parameters`)."""
    joints = []
    n = model.n
    for k, j in enumerate(model.joints):
        m, hx, hy, hz, xx, xy, yy, xz, yz, zz = (float(x) for x in pi[10 * k:10 * k + 10])
        c = [hx / m, hy / m, hz / m]
        Ic = inertia_about_com(m, c, [[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]])
        Ic = [[0.5 * (Ic[r][s] + Ic[s][r]) for s in range(3)] for r in range(3)]
        link = dataclasses.replace(j.link, mass=m, com=tuple(c), inertia=tuple(tuple(r) for r in Ic))
        jm, b = float(pi[10 * n + 3 * k]), float(pi[10 * n + 3 * k + 1])
        act = dataclasses.replace(j.actuator, rotor_inertia=jm, viscous_friction=b)
        joints.append(dataclasses.replace(j, link=link, actuator=act))
    import hashlib

    digest = hashlib.sha256(model.sha256.encode() + np.asarray(pi, dtype="<f8").tobytes()).hexdigest()
    return dataclasses.replace(model, joints=tuple(joints), sha256=digest)     # its own generated code


def _decimation(fs: float, cutoff: float) -> int:
    """Rows per kept row: two kept per cut-off period (a rate read from rounded times, 999.9999 Hz, counts
    as 1000 Hz)."""
    return max(1, int(math.floor(fs / (2 * cutoff) * (1 + 1e-9))))


def prepare(log: LogData, cutoff: float, least_decimation: int = 1):
    """The signals the fit sees: ``(rows kept, q, qd, qdd, tau, decimation)``, every column through the
    same zero-phase filter (none with ``cutoff`` 0), rates and accelerations the log lacks by central
    differences of the filtered positions, the filter's edges (:data:`EDGE_PERIODS` cut-off periods) dropped, decimated to
    two samples per cut-off period (the new Nyquist frequency at the cut-off)."""
    fs = 1.0 / log.period
    if cutoff:
        from scipy.signal import butter, filtfilt

        b, a = butter(4, cutoff / (0.5 * fs))
        pad = min(len(log.t) - 1, EDGE_PERIODS * int(math.ceil(fs / cutoff)))
        filt = lambda x: filtfilt(b, a, x, axis=0, padlen=pad)          # noqa: E731
    else:
        filt = lambda x: x                                  # noqa: E731
    q = filt(log.q)
    qd = filt(log.qd) if log.qd is not None else np.gradient(q, log.t, axis=0)
    qdd = filt(log.qdd) if log.qdd is not None else np.gradient(qd, log.t, axis=0)
    tau = filt(log.tau)
    if cutoff:
        edge = EDGE_PERIODS * int(math.ceil(fs / cutoff))
        D = _decimation(fs, cutoff)
    else:
        edge, D = (0 if log.qd is not None and log.qdd is not None else 1), 1
    D = max(D, int(least_decimation))
    idx = np.arange(edge, len(log.t) - edge, D)
    return idx, q[idx], qd[idx], qdd[idx], tau[idx], D


def identify(model: RobotModel, log: LogData, cutoff: float | None = DEFAULT_CUTOFF,
             holdout: float = DEFAULT_HOLDOUT, dyn=None, prior_weight: float = 1.0) -> Identification:
    """Fit ``model``'s base parameters to ``log`` (module docstring); the model gives the kinematics, the
    gear ratios and the prior of the consistent fit, its generated code (``dyn``, default
    :func:`sdt_sym.control.generated.dynamics_for`) the base regressor ``base_regressor`` (motor side) and
    the base parameters.  ``cutoff``: the low-pass filter's cut-off [Hz] (0 or None: no filter, for a log
    that gives qd and qdd).  ``prior_weight``: the weight of the divergence from the input model in the
    consistent fit, in torque samples.  Raises :class:`IdentificationError`."""
    require("control", "casadi", "scipy", needed_for="identifying parameters")
    src = log.source
    cutoff = float(cutoff or 0.0)
    fs = 1.0 / log.period
    if not (0.0 <= holdout < 1.0):
        raise IdentificationError([f"holdout must be in [0, 1), not {holdout!r}"])
    if cutoff and not (0 < cutoff < 0.5 * fs):
        raise IdentificationError([f"{src}: cut-off {cutoff:g} Hz must be below half the sampling rate "
                                   f"({0.5 * fs:g} Hz)"])
    if not cutoff and (log.qd is None or log.qdd is None):
        raise IdentificationError([f"{src}: without the filter (cut-off 0) the log must give qd_<joint> and "
                                   f"qdd_<joint> columns"])
    if dyn is None:
        from sdt_sym.control.generated import dynamics_for

        dyn = dynamics_for(model)
    base = BaseParameters.of(model, dyn)
    r, n = base.count, model.n
    filter_len = 27                                      # scipy's filtfilt pad length for order 4
    min_rows = (2 * EDGE_PERIODS * int(math.ceil(fs / cutoff)) + filter_len + 1) if cutoff else 0
    D = _decimation(fs, cutoff) if cutoff else 1
    # the base regressor of every kept row is held at once: at most MAX_REGRESSOR_ENTRIES numbers
    D = max(D, int(math.ceil(len(log.t) * n * r / MAX_REGRESSOR_ENTRIES)))
    idx, q, qd, qdd, tau, D = prepare(log, cutoff, D) if len(log.t) > min_rows else ((), None, None, None, None, D)
    K = len(idx)
    K_hold = int(round(holdout * K))
    K_fit = K - K_hold
    if K_fit * n < 2 * r or (holdout and K_hold < 1):
        need = int(math.ceil(2 * r / n / (1 - holdout)) + 1)
        raise IdentificationError([
            f"{src}: too few samples: {len(log.t)} rows give {K_fit} fitted samples of {n} torques after the "
            f"filter's edges and decimation by {D}; the {r} base parameters need at least {2 * r} torque samples "
            f"(about {need * D + min_rows} rows at this rate and cut-off)"])
    still = [k for k in range(n) if np.sqrt(np.mean(qd[:K_fit, k] ** 2)) < REST_RATE]
    if still:
        raise IdentificationError([
            f"{src}: column{'s' if len(still) > 1 else ''} {', '.join(f'q_{model.joint_names[k]}' for k in still)}: "
            f"the joint does not move (RMS rate below {REST_RATE:g} {model.joints[still[0]].unit}/s over the fitted "
            f"rows), so the parameters it moves cannot be identified: a rank-deficient excitation; log a motion of "
            f"every joint (sdt-gen excite)"])
    Yb = np.asarray(dyn.base_regressor(q, qd, qdd), dtype=float).reshape(K, n, r)   # motor side
    fit, hold = slice(0, K_fit), slice(K_fit, K)
    A = Yb[fit].reshape(K_fit * n, r)
    y = tau[fit].reshape(K_fit * n)
    scale = np.linalg.norm(A, axis=0)
    dead = np.nonzero(scale <= 1e-12 * max(scale.max(), 1e-300))[0]
    s = np.linalg.svd(A / np.where(scale > 0, scale, 1.0), compute_uv=False)
    cond = float(s[0] / s[-1]) if s[-1] > 0 else math.inf
    if len(dead) or cond > MAX_CONDITION:
        if len(dead):
            weak = [base.names[i] for i in dead]
        else:
            _, _, Vt = np.linalg.svd(A / scale, full_matrices=False)
            v = Vt[-1]
            order = np.argsort(-np.abs(v))
            weak = [base.names[i] for i in order[:3] if abs(v[i]) > 0.2] or [base.names[order[0]]]
        owner = {nm: (i // 10 if i < 10 * n else (i - 10 * n) // 3) for nm, i in zip(base.names, base.indices)}
        joints = sorted({model.joint_names[owner[w]] for w in weak}, key=model.joint_names.index)
        cols = ", ".join(f"q_{j}" for j in joints)
        raise IdentificationError([
            f"{src}: column{'s' if len(joints) > 1 else ''} {cols}: the motion does not excite the base "
            f"parameter{'s' if len(weak) > 1 else ''} {', '.join(weak)} "
            f"(condition number of the scaled regressor {cond:.3g}, at most {MAX_CONDITION:g}): a rank-deficient "
            f"excitation; log a richer motion of these joints (sdt-gen excite)"])
    # ordinary least squares
    beta_ols, *_ = np.linalg.lstsq(A, y, rcond=None)
    res = (y - A @ beta_ols).reshape(K_fit, n)
    dof = K_fit * n - r
    s2 = float(np.sum(res ** 2)) / dof
    AtA_inv = np.linalg.inv(A.T @ A)
    ols_std = np.sqrt(np.diag(AtA_inv) * s2)
    sigma = np.sqrt(np.sum(res ** 2, axis=0) / (K_fit - r / n))
    sigma = np.where(sigma > 0, sigma, max(float(sigma.max()), 1e-12))
    # weighted least squares: joint k's rows by 1 / sigma_k
    w = np.tile(1.0 / sigma, K_fit)
    Aw, yw = A * w[:, None], y * w
    beta_wls, *_ = np.linalg.lstsq(Aw, yw, rcond=None)
    sw2 = float(np.sum((yw - Aw @ beta_wls) ** 2)) / dof
    H = Aw.T @ Aw
    wls_std = np.sqrt(np.diag(np.linalg.inv(H)) * sw2)
    pi, solver = _consistent_fit(model, base, H, Aw.T @ yw, float(yw @ yw), K_fit * n, tau[fit], Yb[fit],
                                 prior_weight, src)
    beta_phys = base.matrix @ pi

    def rms(beta):
        e = tau[hold] - np.einsum("knr,r->kn", Yb[hold], beta)
        return np.sqrt(np.mean(e ** 2, axis=0)) if K_hold else np.full(n, np.nan)

    out_scale = np.ones(n) if log.motor else np.abs(np.array([j.actuator.gear_ratio for j in model.joints]))
    hold_rms = {k: np.abs(rms(b) * out_scale) for k, b in (("ols", beta_ols), ("wls", beta_wls),
                                                             ("physical", beta_phys))}
    return Identification(model, base, beta_ols, ols_std, beta_wls, wls_std, beta_phys, pi,
                          np.abs(sigma * out_scale), hold_rms, K_fit, K_hold, cutoff, D, cond, log.motor, src, solver)


def _consistent_fit(model, base, H, g, c, N, tau_fit, Yb_fit, weight, src):
    """Full parameters minimising the weighted cost ``beta^T H beta - 2 g^T beta + c`` (``beta = B pi``)
    plus ``weight`` times the divergence from the input model, links in log-Cholesky coordinates."""
    import casadi as ca

    n = model.n
    P = 10 * n
    theta = ca.SX.sym("theta", 10 * n)
    x = ca.SX.sym("x", 3 * n)                          # drive parameters / their scale
    pis, div = [], 0
    for k, j in enumerate(model.joints):
        th = theta[10 * k:10 * k + 10]
        al, d1, d2, d3, s12, s23, s13, t1, t2, t3 = (th[a] for a in range(10))
        e = ca.exp(al)
        U = e * ca.vertcat(ca.horzcat(ca.exp(d1), s12, s13, t1), ca.horzcat(0, ca.exp(d2), s23, t2),
                           ca.horzcat(0, 0, ca.exp(d3), t3), ca.horzcat(0, 0, 0, 1))
        J = ca.mtimes(U, U.T)
        J0 = _prior_pseudo_inertia(j)
        J0inv = np.linalg.inv(J0)
        logdet = 2 * (4 * al + d1 + d2 + d3)
        div += -logdet + math.log(np.linalg.det(J0)) + ca.trace(ca.mtimes(ca.DM(J0inv), J)) - 4
        Sig = J[:3, :3]
        tr = Sig[0, 0] + Sig[1, 1] + Sig[2, 2]
        I = tr * ca.DM.eye(3) - Sig
        pis += [J[3, 3], J[0, 3], J[1, 3], J[2, 3], I[0, 0], I[0, 1], I[1, 1], I[0, 2], I[1, 2], I[2, 2]]
    prior = full_parameters(model)
    # drive parameters: scale = the larger of the input's value and the value that would explain the
    # joint's RMS torque by its column alone
    Yfull_cols = np.zeros(3 * n)
    rms_tau = np.sqrt(np.mean(tau_fit ** 2, axis=0))
    for k in range(n):
        for a in range(3):
            ci = P + 3 * k + a
            colvals = None
            if ci in base.indices:
                colvals = Yb_fit[:, k, base.indices.index(ci)]
            Yfull_cols[3 * k + a] = (rms_tau[k] / max(np.sqrt(np.mean(colvals ** 2)), 1e-300)
                                     if colvals is not None else 0.0)
    x0 = prior[P:]
    xs = np.maximum(np.abs(x0), Yfull_cols)
    xs = np.where(xs > 0, xs, 1.0)
    drive = x * xs
    pi_sx = ca.vertcat(*pis, drive)
    beta = ca.mtimes(ca.DM(base.matrix), pi_sx)
    cost = (ca.mtimes([beta.T, ca.DM(H), beta]) - 2 * ca.dot(ca.DM(g), beta) + c)
    reg = div + ca.sumsqr(x - x0 / xs)
    obj = (cost + weight * reg) / N
    th0 = np.concatenate([_log_cholesky(_prior_pseudo_inertia(j)) for j in model.joints])
    v = ca.vertcat(theta, x)
    options = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes", "ipopt.tol": 1e-10,
               "ipopt.max_iter": 3000, "ipopt.bound_relax_factor": 0.0}
    solver = ca.nlpsol("consistent", "ipopt", {"x": v, "f": obj}, options)
    lbx = np.concatenate([np.full(10 * n, -np.inf), np.zeros(3 * n)])
    res = solver(x0=np.concatenate([th0, x0 / xs]), lbx=lbx, ubx=np.inf)
    stats = solver.stats()
    ok = bool(stats.get("success", False))
    if not ok and stats.get("return_status") == "Maximum_Iterations_Exceeded":
        # IPOPT's monotone barrier can stall on a flat valley of the log-Cholesky coordinates (a link the
        # motion barely excites): continue from where it stopped with the adaptive barrier update
        again = ca.nlpsol("consistent", "ipopt", {"x": v, "f": obj},
                          dict(options, **{"ipopt.mu_strategy": "adaptive"}))
        res = again(x0=res["x"], lbx=lbx, ubx=np.inf)
        stats = again.stats()
        ok = bool(stats.get("success", False))
    vs = np.array(res["x"]).ravel()
    vs[10 * n:] = np.maximum(vs[10 * n:], 0.0)
    pi = np.array(ca.Function("pi", [v], [pi_sx])(vs)).ravel()
    if not ok or not np.all(np.isfinite(pi)):
        raise IdentificationError([f"{src}: the physically consistent fit did not converge "
                                   f"(IPOPT: {stats.get('return_status', '?')})"])
    return pi, {"status": stats.get("return_status"), "iterations": stats.get("iter_count")}


# --------------------------------------------------------------------------- writing the model back
def _number(x: float) -> float:
    """A fitted number as written: 9 significant digits (a consistent body stays consistent: the reader
    checks the file as written)."""
    return float(f"{x:.9g}") + 0.0                       # + 0.0: no -0.0 in the file


def write_identified(path: str | Path, ident: Identification, display: str | None = None,
                     out_display: str | None = None) -> str:
    """The model file's text with the identified masses, centres of mass, inertias, rotor inertias and
    viscous frictions; every comment and the layout of the rest kept (``tomlkit``).  The text is read back
    by the model reader, which must see exactly the identified model; else :class:`IdentificationError`."""
    require("gen", "tomlkit", needed_for="identify --out")
    import tomlkit
    from tomlkit.exceptions import TOMLKitError
    from tomlkit.items import Float, Integer

    display = display or str(path)
    raw = Path(path).read_bytes()
    try:
        doc = tomlkit.parse(raw.decode("utf-8"))
    except (TOMLKitError, UnicodeDecodeError) as exc:
        raise IdentificationError([f"{display}: TOML syntax error: {exc}"]) from None
    new = model_with(ident.model, ident.pi)
    tjs = {str(tj.get("name")): tj for tj in doc.get("joint", []) if isinstance(tj.get("name"), str)}

    def put(container, key, value):
        item = tomlkit.item(value)
        old = container.get(key) if hasattr(container, "get") else None
        if isinstance(old, (Float, Integer)) and not isinstance(old, bool):
            for attr in ("indent", "comment_ws", "comment", "trail"):
                setattr(item.trivia, attr, getattr(old.trivia, attr))
        container[key] = item

    expect = []
    for j in new.joints:
        tj = tjs.get(j.name)
        where = f"{display}: joint '{j.name}'"
        if tj is None:
            raise IdentificationError([f"{where}: not found in the file"])
        try:
            link = tj["link"]
            put(link, "mass", _number(j.link.mass))
            com = tomlkit.array([_number(x) for x in j.link.com])
            old = link.get("com")
            if old is not None and hasattr(old, "trivia"):
                for attr in ("indent", "comment_ws", "comment", "trail"):
                    setattr(com.trivia, attr, getattr(old.trivia, attr))
            link["com"] = com
            inertia = link["inertia"]
            I = j.link.inertia
            for key, (a, b) in (("xx", (0, 0)), ("yy", (1, 1)), ("zz", (2, 2)), ("xy", (0, 1)), ("xz", (0, 2)),
                                ("yz", (1, 2))):
                put(inertia, key, _number(I[a][b]))
            if "actuator" not in tj:
                tj["actuator"] = tomlkit.table()
            put(tj["actuator"], "rotor_inertia", _number(j.actuator.rotor_inertia))
            put(tj["actuator"], "viscous_friction", _number(j.actuator.viscous_friction))
        except (KeyError, TypeError, TOMLKitError) as exc:
            raise IdentificationError([f"{where}: cannot update the link and actuator ({exc})"]) from None
        link_w = dataclasses.replace(j.link, mass=_number(j.link.mass), com=tuple(_number(x) for x in j.link.com),
                                     inertia=tuple(tuple(_number(I[min(a, b)][max(a, b)]) for b in range(3))
                                                   for a in range(3)))
        act_w = dataclasses.replace(j.actuator, rotor_inertia=_number(j.actuator.rotor_inertia),
                                    viscous_friction=_number(j.actuator.viscous_friction))
        expect.append(dataclasses.replace(j, link=link_w, actuator=act_w))
    text = tomlkit.dumps(doc)
    out_display = out_display or display                 # the read-back's warnings name the file to be written
    try:
        after = parse_model(parse_toml(text.encode("utf-8"), out_display), source=out_display)
    except ModelError as exc:
        raise IdentificationError([f"{display}: the identified model would not be a valid model file: "
                                   f"{exc.problems[0]}"]) from None
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")                  # the input's own warnings were shown when it was loaded
        before = parse_model(parse_toml(raw, display), source=out_display)
    if dataclasses.replace(after, sha256="") != dataclasses.replace(before, joints=tuple(expect), sha256=""):
        raise IdentificationError([f"{display}: the edited file does not read back as the identified model"])
    problems = consistency_problems(after)
    if problems:
        raise IdentificationError([f"{display}: {p}" for p in problems])
    return text
