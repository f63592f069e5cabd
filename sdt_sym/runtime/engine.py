"""The compiled closed-loop engine: ``<name>_simulate`` in the model's one library.

The whole loop (controller, plant, RK4) runs in C, one call per chunk of the
motion; Python only prepares the arrays.  ``<name>_sim.h`` documents the plants,
the controller modes and the state layout.  The engine is a method of the model's
Python extension (the same library that holds the dynamics, built and checked as
:mod:`sdt_sym.runtime.loader` describes), which parses :class:`SimOptions` into the
C structs itself: Python mirrors no struct.  Another plant (another model's, or a
parametric one) is handed over as a capsule holding its C function's address.
:meth:`Engine.run_lanes` advances several runs together (``<name>_simulate_lanes``),
the parametric plant of all of them batched at each RK4 stage.
"""
from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from sdt_sym.model.options import Feedforward, Plant
from sdt_sym.runtime.loader import extension_for, import_extension, real_array

__all__ = ["Engine", "EngineRun", "Feedforward", "Plant", "SimOptions", "SimulationError", "SimulationResult",
           "MAX_LANES", "engine_for"]


class SimulationError(RuntimeError):
    """The engine refused its input or the closed loop diverged; one line, with the time."""


@dataclass(frozen=True)
class SimulationResult:
    t: np.ndarray           # (K-1,) end of each period, s
    error: np.ndarray       # (K-1, n) q_ref - q at the end of each period, rad
    tau_motor: np.ndarray   # (K-1, n) torque held over each period, N m (motor side)
    saturation: np.ndarray  # (K-1,) bit masks

    @property
    def max_abs_error(self) -> np.ndarray:
        return np.max(np.abs(self.error), axis=0)

    @property
    def rms_error(self) -> np.ndarray:
        return np.sqrt(np.mean(self.error**2, axis=0))


@dataclass(frozen=True, kw_only=True)
class SimOptions:
    """One simulation run (see ``<name>_sim.h``).

    ``plant``: :attr:`Plant.LTI` (eq. 5 per joint at ``jeff``) or :attr:`Plant.NONLINEAR`
    (the coupled chain, rotors reflected).  ``continuous``: the PD law at every RK4
    stage on the linearly interpolated reference (the paper's Simulink models); else
    the generated controller once per period, its torque held.  ``load`` (LTI): apply
    T_L.  ``amplitude``, ``omega_d``: the plant's load error ``T^_L (1 + A sin(omega_d t))``.
    ``saturation``: clip at the model's rated torques.  ``counts_per_rev``: motor
    encoder resolution (discrete controller only; 0 = exact).  ``omega_s``,
    ``zeta_s``, ``phi``: a structural mode per joint on the LTI plant (0 = rigid).
    ``plant_model``: another plant of the same joints (an :class:`Engine` of another
    generated model: a payload, other mass properties; or a parametric plant), anything
    with ``name``, ``joint_names`` and ``plant_capsule`` (and ``plant_parameters``, passed
    with each run, for a parametric one's capsule); this model's controller and
    T^_L drive it.
    """

    plant: Plant = Plant.LTI
    continuous: bool = True
    substeps: int = 1
    load: bool = True
    jeff: tuple[float, ...] | None = None
    amplitude: float = 0.0
    omega_d: float = 0.0
    saturation: bool = False
    counts_per_rev: float = 0.0
    omega_s: float = 0.0
    zeta_s: float = 0.02
    phi: float = 0.5
    plant_model: object | None = None

    def check(self, n: int) -> None:
        problems = []
        if not isinstance(self.plant, Plant):
            problems.append(f"plant must be a Plant ({', '.join(f'Plant.{m.name}' for m in Plant)}), not "
                            f"{self.plant!r}")
        if self.plant == Plant.LTI and (self.jeff is None or len(self.jeff) != n
                                        or not all(math.isfinite(j) and j > 0 for j in self.jeff)):
            problems.append(f"the LTI plant needs {n} positive effective inertias (jeff)")
        if not (isinstance(self.substeps, int) and self.substeps >= 1):
            problems.append(f"substeps must be an integer >= 1, not {self.substeps!r}")
        if not (math.isfinite(self.counts_per_rev) and self.counts_per_rev >= 0):
            problems.append(f"counts_per_rev must be >= 0, not {self.counts_per_rev!r}")
        if self.counts_per_rev and self.continuous:
            problems.append("encoder quantisation needs the discrete controller (continuous=False)")
        if self.omega_s:
            if self.plant != Plant.LTI:
                problems.append("the structural mode is modelled on the LTI plant only")
            if not (self.omega_s > 0 and 0 < self.phi < 1 and self.zeta_s >= 0):
                problems.append("structural mode: omega_s > 0, 0 < phi < 1 and zeta_s >= 0 are needed")
        if self.plant_model is not None and self.plant != Plant.NONLINEAR:
            problems.append("a plant model applies to the nonlinear plant only")
        if not (math.isfinite(self.amplitude) and math.isfinite(self.omega_d)):
            problems.append("amplitude and omega_d must be finite")
        if problems:
            raise SimulationError("; ".join(problems))


@dataclass(frozen=True)
class EngineRun(SimulationResult):
    """A :class:`SimulationResult` with the reference, the final state and the wall time."""

    q_ref: np.ndarray = field(default=None, repr=False)     # (K-1, n) at the ends of the periods
    state: np.ndarray = field(default=None, repr=False)     # (5, n) final state
    seconds: float = 0.0

    @property
    def q(self) -> np.ndarray:
        """Actual (load-side) joint angles at the ends of the periods."""
        return self.q_ref - self.error


#: Runs one :meth:`Engine.run_lanes` call takes at most (``<NAME>_SIM_LANES_MAX``).
MAX_LANES = 64

#: The engine's negative return codes (``<name>_sim.h``), in words.
_FAILURES = {-1: "bad input (a non-finite or non-increasing reference sample, or a bad option)",
             -2: "a generated dynamics function failed", -3: "the closed loop diverged",
             -4: "out of memory"}


class Engine:
    """The compiled closed loop of one generated model: ``simulate`` of its extension."""

    def __init__(self, module, name: str, joint_names: tuple[str, ...], library: Path):
        self.name, self.n, self.joint_names = name, len(joint_names), tuple(joint_names)
        self.library = Path(library)
        self._module = module
        if getattr(module, "DOF", None) != self.n:
            raise SimulationError(f"{self.library}: a library of {getattr(module, 'DOF', '?')} joints, not {self.n}")
        #: this model's plant (``<name>_motor_forward_dynamics``), for another model's engine
        self.plant_capsule = module.plant_capsule

    @classmethod
    def from_library(cls, library: Path, name: str, joint_names: tuple[str, ...]) -> Engine:
        """The engine of an already built extension file (a copy shipped to a worker
        that has neither the generated sources nor a compiler)."""
        return cls(import_extension(Path(library), name), name, joint_names, library)

    def _inputs(self, traj, kp, kd, feedforward, options, state):
        """A run's checked inputs: the reference's arrays, the state, the outputs and simulate's keywords."""
        n = self.n
        if not isinstance(options, SimOptions):
            raise SimulationError(f"{self.name}: options must be SimOptions, not {type(options).__name__}")
        options.check(n)
        if isinstance(feedforward, bool) or not isinstance(feedforward, (int, np.integer)) or \
                int(feedforward) not in {m.value for m in Feedforward}:
            raise SimulationError(f"{self.name}: feedforward must be a Feedforward "
                                  f"({', '.join(f'Feedforward.{m.name}' for m in Feedforward)}), not {feedforward!r}")
        feedforward = Feedforward(int(feedforward))
        t = real_array(traj.t, f"{self.name}: the reference's t")
        Q, QD, QDD = (real_array(a, f"{self.name}: the reference's {w}")
                      for w, a in (("q", traj.q), ("qd", traj.qd), ("qdd", traj.qdd)))
        K = len(t)
        if t.ndim != 1 or K < 2 or any(a.shape != (K, n) for a in (Q, QD, QDD)):
            raise SimulationError(f"{self.name}: the reference needs >= 2 samples of {n} joints")
        kp, kd = real_array(kp, f"{self.name}: kp"), real_array(kd, f"{self.name}: kd")
        if kp.shape != (n,) or kd.shape != (n,) or not (np.all(np.isfinite(kp)) and np.all(np.isfinite(kd))):
            raise SimulationError(f"{self.name}: gains must be {n} finite numbers each")
        plant = options.plant_model
        if plant is not None and (plant.n != n or tuple(plant.joint_names) != self.joint_names):
            raise SimulationError(f"plant model {plant.name} has joints {', '.join(plant.joint_names)}; the "
                                  f"controller's model {self.name} has {', '.join(self.joint_names)}")
        if state is None:
            state = np.vstack([Q[0], QD[0], Q[0], QD[0], np.full(n, np.nan)])
        state = real_array(state, f"{self.name}: state").reshape(5, n).copy()
        err, tau = np.empty((K - 1, n)), np.empty((K - 1, n))
        sat = np.zeros(K - 1, dtype=np.intc)
        kw = dict(kp=kp, kd=kd, feedforward=int(feedforward), saturation=bool(options.saturation),
                  plant=int(options.plant), continuous=int(bool(options.continuous)), substeps=options.substeps,
                  load=int(bool(options.load)), jeff=None if options.jeff is None else real_array(options.jeff, "jeff"),
                  amplitude=float(options.amplitude), omega_d=float(options.omega_d),
                  counts_per_rev=float(options.counts_per_rev), omega_s=float(options.omega_s),
                  zeta_s=float(options.zeta_s), phi=float(options.phi),
                  plant_model=plant.plant_capsule if plant is not None else None)
        if plant is not None and getattr(plant, "plant_parameters", None) is not None:
            kw["plant_parameters"] = real_array(plant.plant_parameters, f"{plant.name}: the inertial parameters")
        return (t, Q, QD, QDD, state, err, tau, sat), kw

    def _failure(self, rc: int, i: int, t: np.ndarray) -> SimulationError:
        what = _FAILURES.get(rc, f"code {rc}")
        return SimulationError(f"{self.name}: {what} at t = {t[min(i, len(t) - 1)]:.4f} s (sample {i})")

    def run(self, traj, kp, kd, feedforward: Feedforward, options: SimOptions, state=None, chunk: int | None = None,
            progress=None) -> EngineRun:
        """Simulate the closed loop over a sampled reference (``t, q, qd, qdd``).

        ``feedforward``: a :class:`Feedforward` (PD alone, + T^_L: the paper's computed
        torque, + the whole inverse dynamics).

        ``state``: the initial state (5, n); default: at rest on the reference's first
        sample.  ``chunk``: periods per C call (for ``progress(fraction)``).
        """
        arrays, kw = self._inputs(traj, kp, kd, feedforward, options, state)
        t, Q, _, _, state, err, tau, sat = arrays
        K = len(t)
        step = max(1, int(chunk or K))
        t0 = time.perf_counter()
        for a in range(0, K - 1, step):
            b = min(K - 1, a + step)                   # periods a .. b-1 use samples a .. b
            rc, i = self._module.simulate(*arrays, start=a, stop=b, **kw)
            if rc != 0:
                raise self._failure(rc, i, t)
            if progress:
                progress(b / (K - 1))
        seconds = time.perf_counter() - t0
        return EngineRun(t[1:], err, tau, sat.astype(int), q_ref=Q[1:], state=state, seconds=seconds)

    def run_lanes(self, runs) -> list[EngineRun | SimulationError]:
        """Several runs advanced together (``<name>_simulate_lanes``, at most :data:`MAX_LANES`):
        ``runs`` a sequence of ``(traj, kp, kd, feedforward, options)`` or ``(..., options, state)``,
        each what :meth:`run` takes.  Period by period, the parametric plant of every run still
        going is evaluated in one batch (eight states an AVX-512 instruction where the processor
        has AVX-512F); a run that finishes or fails drops out.  Each run's result is what
        :meth:`run` would return, or the :class:`SimulationError` it would raise (returned, not
        raised: the other runs' results stand).  The batch's plant is within 1e-15 of the scalar
        one relative to each output's magnitude (``sdt_sym.codegen.lanes``), so the runs agree with
        :meth:`run`'s to the bound of the lanes, not to the bit.  ``seconds``: the lockstep call's
        wall time divided among its runs."""
        runs = list(runs)
        if not 1 <= len(runs) <= MAX_LANES:
            raise SimulationError(f"{self.name}: run_lanes takes 1 to {MAX_LANES} runs, not {len(runs)}")
        calls = []
        for r in runs:
            if not isinstance(r, (tuple, list)) or len(r) not in (5, 6):
                raise SimulationError(f"{self.name}: each run is (traj, kp, kd, feedforward, options[, state])")
            arrays, kw = self._inputs(*r[:5], r[5] if len(r) == 6 else None)
            calls.append((arrays, dict(kw, start=0, stop=len(arrays[0]) - 1)))
        t0 = time.perf_counter()
        codes = self._module.simulate_lanes(calls)
        seconds = (time.perf_counter() - t0) / len(runs)
        out: list[EngineRun | SimulationError] = []
        for (arrays, _), (rc, i) in zip(calls, codes):
            t, Q, _, _, state, err, tau, sat = arrays
            out.append(self._failure(rc, i, t) if rc != 0 else
                       EngineRun(t[1:], err, tau, sat.astype(int), q_ref=Q[1:], state=state, seconds=seconds))
        return out


_ENGINES: dict[tuple, Engine] = {}
_ENGINES_LOCK = threading.Lock()


def engine_for(dyn) -> Engine:
    """The engine of a loaded :class:`~sdt_sym.runtime.loader.GeneratedDynamics`: its
    compiled extension (built now when the dynamics run on the CasADi fallback; a
    :class:`~sdt_sym.runtime.build.BuildError` without a C compiler), one per process and
    generated folder (threads asking at once share one)."""
    key = (str(Path(dyn.directory).resolve()), dyn.manifest["files"].get(f"{dyn.name}_sim.c"))
    with _ENGINES_LOCK:
        if key not in _ENGINES:
            if f"{dyn.name}_sim.c" not in dyn.manifest["files"]:
                raise SimulationError(f"{dyn.directory}: no {dyn.name}_sim.c; rerun `sdt-gen --model {dyn.name}`")
            library, module = extension_for(dyn)
            _ENGINES[key] = Engine(module, dyn.name, dyn.joint_names, library)
        return _ENGINES[key]


