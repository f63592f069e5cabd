"""The lockstep engine (``Engine.run_lanes``, ``<name>_simulate_lanes``) against the
single-run engine (``Engine.run``): runs of differing parameters, gains, options and
durations, one diverging and one whose parameters make the mass matrix indefinite,
advanced together; every output of every run equal to the bit, every failure the
same line."""
from __future__ import annotations

import dataclasses
import functools

import numpy as np
import pytest

from sdt_sym import load_model

pytestmark = pytest.mark.cc


@functools.lru_cache(maxsize=None)
def _setup():
    from sdt_sym.control.generated import dynamics_for
    from sdt_sym.control.sweep_plant import ParametricPlant, body_parameters
    from sdt_sym.model.motion import load_motion, sample
    from sdt_sym.runtime.engine import engine_for

    m = load_model("sdt")
    eng = engine_for(dynamics_for(m))
    plant = ParametricPlant(eng.library, m.name, m.joint_names)       # the engine's own library: its batch
    full = sample(load_motion("typical", m.joint_names), m.joint_names)
    return m, eng, plant, body_parameters(m), full


def _window(full, start: int, length: int):
    s = slice(start, start + length)
    return dataclasses.replace(full, t=full.t[s] - full.t[start], q=full.q[s], qd=full.qd[s], qdd=full.qdd[s])


def _runs():
    from sdt_sym.model.options import Feedforward, Plant
    from sdt_sym.runtime.engine import SimOptions

    m, eng, plant, p0, full = _setup()
    i0 = max(0, int(np.argmax(np.abs(full.qdd).sum(axis=1))) - 300)   # where the arm accelerates
    kp, kd = np.array([900.0, 700.0, 500.0, 400.0]), np.array([60.0, 50.0, 40.0, 30.0])
    rng = np.random.default_rng(3)
    p_bad = -100.0 * p0                                                # negative masses and inertias: a pivot < 0

    def nl(p, **kw):
        return SimOptions(plant=Plant.NONLINEAR, plant_model=plant.with_parameters(p), **kw)

    runs = []
    for k in range(7):                                                 # differing parameters and lengths
        p = p0 * rng.uniform(0.8, 1.25, p0.shape)
        opt = nl(p, continuous=bool(k % 2), saturation=k % 3 == 0, counts_per_rev=4096.0 * (k % 2 == 0),
                 amplitude=0.1 * k, omega_d=2.0 + k, substeps=1 + (k == 4))
        runs.append((_window(full, i0 + 37 * k, 300 + 90 * k), kp * (1 + 0.1 * k), kd, Feedforward(k % 3), opt))
    runs.append((_window(full, i0, 500), kp * 1e6, kd * 1e3, Feedforward.NONE, nl(p0, continuous=False)))  # diverges
    runs.append((_window(full, i0, 400), kp, kd, Feedforward.NONE, nl(p_bad, continuous=False)))           # plant fails
    runs.append((_window(full, i0, 350), kp, kd, Feedforward.LOAD_TORQUE,                                        # own plant
                 SimOptions(plant=Plant.NONLINEAR, continuous=False, amplitude=0.2, omega_d=3.0)))
    return eng, runs


def _same(a, b) -> None:
    for f in ("t", "error", "tau_motor", "saturation", "q_ref", "state", "q"):
        assert np.array_equal(getattr(a, f), getattr(b, f), equal_nan=True), f


def test_lockstep_runs_equal_single_runs_to_the_bit():
    from sdt_sym.runtime.engine import SimulationError

    eng, runs = _runs()
    single = []
    for r in runs:
        try:
            single.append(eng.run(*r))
        except SimulationError as exc:
            single.append(exc)
    kinds = [type(s).__name__ for s in single]
    assert "diverged" in str(single[7]) and "dynamics function failed" in str(single[8]), kinds
    assert all(not isinstance(s, SimulationError) for s in single[:7] + single[9:]), kinds
    assert np.count_nonzero(single[0].saturation) > 0                  # the saturation flags are exercised
    for lanes in (runs, runs[::-1], runs[3:5]):                        # any order and group: the same results
        got = eng.run_lanes(lanes)
        want = [single[next(i for i, x in enumerate(runs) if x is r)] for r in lanes]
        for g, w in zip(got, want):
            assert type(g) is type(w)
            if isinstance(w, SimulationError):
                assert str(g) == str(w)
            else:
                _same(g, w)


def test_lockstep_refuses_bad_runs_as_the_single_engine_does():
    from sdt_sym.runtime.engine import MAX_LANES, SimulationError

    eng, runs = _runs()
    with pytest.raises(SimulationError, match="run_lanes takes 1 to"):
        eng.run_lanes([])
    with pytest.raises(SimulationError, match="run_lanes takes 1 to"):
        eng.run_lanes(runs[:1] * (MAX_LANES + 1))
    with pytest.raises(SimulationError, match="gains must be"):
        eng.run_lanes([runs[0], (runs[1][0], runs[1][1][:2]) + runs[1][2:]])
    with pytest.raises(SimulationError, match=r"each run is \(traj"):
        eng.run_lanes([runs[0][:3]])
    with pytest.raises(ValueError, match="simulate_lanes takes 1 to"):
        eng._module.simulate_lanes([])
    with pytest.raises(TypeError, match="must be a tuple"):
        eng._module.simulate_lanes([1])
