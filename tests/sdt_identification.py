"""Identification of the SDT from its own closed loop: the pipeline the slow test and
``benchmarks/identification.py`` share.

* **The hidden truth.**  The bundled ``sdt`` with other mass properties, as a real machine
  would differ from its design (:data:`TRUTH`): every link's mass and inertia scaled, and a
  heavier pilot sitting off the gimbal centre (a point mass in the cabin's frame), so that the
  cabin is no longer balanced.  The plant is the model's parametric plant
  (:mod:`sdt_sym.control.sweep_plant`) with the truth's parameters; its rotor inertias and
  viscous frictions are the model file's (the truth's drive parameters), with no Coulomb friction.
* **The machine.**  The generated controller of the bundled model (the design, as the machine's
  controller was built), with the Table 1 gains of eqs. (4), (7), (8) along the typical motion and
  the paper's computed torque (PD + T^_L), discrete at 1 kHz, saturating at the rated torques,
  reading 2^20-count motor encoders (:data:`COUNTS_PER_REV`).
* **The log.**  :func:`sdt_sym.control.identify.closed_loop_log`: encoder readings and the motor
  torques with white noise of 1 % of each motor's rated torque (:data:`NOISE_SHARE`).
* **The excitation.**  A Fourier motion per joint (Swevers, Ganseman, Tukel, De Schutter and
  Van Brussel 1997: ``q_k(t) = sum_l a_kl / (l w_f) sin(l w_f t) - b_kl / (l w_f) cos(l w_f t)``,
  five harmonics of 0.1 Hz, seeded coefficients) scaled per joint until it stays within half of
  every joint's speed and acceleration limits and 60 % of each motor's rated torque by the design's
  inverse dynamics.
* **The identification.**  From the log alone, with the bundled model file as the input (its masses
  are the prior of the consistent fit; the truth is never shown to it).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from types import SimpleNamespace

import numpy as np

from sdt_sym.control.generated import dynamics_for
from sdt_sym.control.identify import LogData, closed_loop_log, full_parameters, identify, prepare
from sdt_sym.control.sweep_plant import body_parameters, parametric_plant, perturbed_model
from sdt_sym.control.tuning import tune
from sdt_sym.model.motion import load_motion, sample
from sdt_sym.model.options import Feedforward
from sdt_sym.model.robot import load_model

#: The hidden truth: factors on each link's mass and inertia about its centre of mass, and a pilot
#: heavier by PAYLOAD kg at PAYLOAD_AT in the cabin's frame (m).
TRUTH = {"mass": {"planetary": 1.04, "yaw": 0.93, "roll": 1.08, "pitch": 1.05},
         "inertia": {"planetary": 1.02, "yaw": 1.10, "roll": 0.92, "pitch": 1.06}}
PAYLOAD = 25.0
PAYLOAD_AT = (0.06, -0.04, 0.05)
#: Motor encoder counts per revolution.
COUNTS_PER_REV = 2.0 ** 20
#: Torque noise, the share of each motor's rated torque (standard deviation, motor side).
NOISE_SHARE = 0.01
#: The excitation: base frequency [Hz], harmonics, duration [s], period [s], seed.
BASE_HZ, HARMONICS, DURATION, PERIOD, SEED = 0.1, 5, 60.0, 0.001, 11


def truth_model(model):
    return perturbed_model(model, TRUTH["mass"], TRUTH["inertia"], payload_link="pitch", payload_mass=PAYLOAD,
                           payload_position=PAYLOAD_AT)


def fourier_excitation(model, dyn, duration=DURATION, period=PERIOD, base_hz=BASE_HZ, harmonics=HARMONICS,
                       seed=SEED):
    """The reference (t, q, qd, qdd) of the module docstring's excitation."""
    rng = np.random.default_rng(seed)
    n = model.n
    t = np.arange(int(round(duration / period)) + 1) * period
    wf = 2 * math.pi * base_hz
    coef = rng.standard_normal((n, harmonics, 2)) / np.arange(1, harmonics + 1)[None, :, None]

    def series(scale):
        q = np.zeros((len(t), n))
        qd, qdd = q.copy(), q.copy()
        for k in range(n):
            for l in range(1, harmonics + 1):
                a, b = scale[k] * coef[k, l - 1]
                w = l * wf
                s, c = np.sin(w * t), np.cos(w * t)
                q[:, k] += a / w * s - b / w * c
                qd[:, k] += a * c + b * s
                qdd[:, k] += -a * w * s + b * w * c
        return q, qd, qdd

    scale = np.ones(n)
    q, qd, qdd = series(scale)
    for k, j in enumerate(model.joints):
        lim = [0.5 * j.qd_max / np.max(np.abs(qd[:, k])) if j.qd_max else math.inf,
               0.5 * j.qdd_max / np.max(np.abs(qdd[:, k])) if j.qdd_max else math.inf]
        scale[k] = min(lim)
    r = np.array([j.actuator.gear_ratio for j in model.joints])
    jm = np.array([j.actuator.rotor_inertia for j in model.joints])
    rated = np.array([j.actuator.rated_torque for j in model.joints])
    for _ in range(60):
        q, qd, qdd = series(scale)
        tau_m = np.asarray(dyn.inverse_dynamics(q[::10], qd[::10], qdd[::10])) / r + jm * r * qdd[::10]
        ratio = np.max(np.abs(tau_m), axis=0) / (0.6 * rated)
        if np.all(ratio <= 1):
            break
        scale = np.where(ratio > 1, scale * 0.9, scale)
    return SimpleNamespace(t=t, q=q, qd=qd, qdd=qdd, period=period, motion="fourier", scale=scale)


@dataclass
class Proof:
    model: object
    truth: object
    ident: object
    log: LogData
    run: object
    beta_true: np.ndarray
    noise: np.ndarray                     # per joint std of the injected noise, N m motor side
    filtered_noise_rms: np.ndarray        # that noise through the fit's filter and decimation, held-out rows
    true_holdout_rms: np.ndarray          # the true parameters' prediction error on the same rows
    excitation: object
    kp: list
    kd: list


def run_proof(seed: int = 0, excitation=None, identify_kwargs=None) -> Proof:
    model = load_model("sdt")
    dyn = dynamics_for(model)
    truth = truth_model(model)
    plant, _ = parametric_plant(model)
    plant = plant.with_parameters(body_parameters(truth))
    typical = sample(load_motion("typical", model.joint_names), model.joint_names)
    rows = tune(dyn.effective_inertia(typical.q), typical.t, model.joint_names, model.lowest_natural_frequency)
    kp, kd = [x.kp for x in rows], [x.kd for x in rows]
    exc = excitation or fourier_excitation(model, dyn)
    sigma = NOISE_SHARE * np.array([j.actuator.rated_torque for j in model.joints])
    kw = dict(plant=plant, counts_per_rev=COUNTS_PER_REV)
    log, run = closed_loop_log(model, dyn, exc, kp, kd, Feedforward.LOAD_TORQUE, torque_noise=sigma, seed=seed,
                               **kw)
    clean, _ = closed_loop_log(model, dyn, exc, kp, kd, Feedforward.LOAD_TORQUE, **kw)
    ident = identify(model, log, dyn=dyn, **(identify_kwargs or {}))
    beta_true = ident.base.matrix @ full_parameters(truth)
    # the injected noise as the fit sees it: through the same filter, at the held-out rows
    noise_log = LogData("noise", log.t, log.q, None, None, log.tau - clean.tau, True)
    idx, q, qd, qdd, tau_noise, _ = prepare(noise_log, ident.cutoff)
    hold = slice(ident.fit_rows, ident.fit_rows + ident.holdout_rows)
    filtered = np.sqrt(np.mean(tau_noise[hold] ** 2, axis=0))
    _, q, qd, qdd, tau, _ = prepare(log, ident.cutoff)
    Yb = np.asarray(dyn.base_regressor(q[hold], qd[hold], qdd[hold]))
    true_rms = np.sqrt(np.mean((tau[hold] - Yb @ beta_true) ** 2, axis=0))
    return Proof(model, truth, ident, log, run, beta_true, sigma, filtered, true_rms, exc, kp, kd)
