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
* **The excitation.**  ``sdt-gen excite --duration 60`` (:mod:`sdt_sym.control.excitation`): a Fourier
  series per joint, rest to rest, optimised for the condition number of the stacked base regressor
  within the joints' limits and 90 % of the motors' ratings (by the design's dynamics).
* **The identification.**  From the log alone, with the bundled model file as the input (its masses
  are the prior of the consistent fit; the truth is never shown to it).
"""
from __future__ import annotations

from dataclasses import dataclass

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
#: The excitation's duration (its base period) and the interpolation period [s].
DURATION, PERIOD = 60.0, 0.001


def truth_model(model):
    return perturbed_model(model, TRUTH["mass"], TRUTH["inertia"], payload_link="pitch", payload_mass=PAYLOAD,
                           payload_position=PAYLOAD_AT)


def excitation(model, dyn, duration=DURATION, period=PERIOD):
    """The reference: ``sdt-gen excite --duration 60`` (:func:`sdt_sym.control.excitation.excite`), sampled at
    ``period``; computed once per process."""
    key = (model.sha256, duration, period)
    if key not in _EXCITATIONS:
        from sdt_sym.control.excitation import excite

        ex = excite(model, dyn, duration, period=period)
        _EXCITATIONS[key] = (ex, sample(ex.program, model.joint_names))
    return _EXCITATIONS[key]


_EXCITATIONS: dict = {}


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
    clean: LogData                        # the same log without the noise


def run_proof(seed: int = 0, reference=None, identify_kwargs=None) -> Proof:
    model = load_model("sdt")
    dyn = dynamics_for(model)
    truth = truth_model(model)
    plant, _ = parametric_plant(model)
    plant = plant.with_parameters(body_parameters(truth))
    typical = sample(load_motion("typical", model.joint_names), model.joint_names)
    rows = tune(dyn.effective_inertia(typical.q), typical.t, model.joint_names, model.lowest_natural_frequency)
    kp, kd = [x.kp for x in rows], [x.kd for x in rows]
    exc = reference if reference is not None else excitation(model, dyn)[1]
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
    return Proof(model, truth, ident, log, run, beta_true, sigma, filtered, true_rms, exc, kp, kd, clean)
