"""The compiled closed-loop engine: ``generated/<name>/<name>_sim.c`` through ctypes.

The whole loop (controller, plant, RK4) runs in C, one call per chunk of the
motion; Python only prepares the arrays.  ``<name>_sim.h`` documents the plants,
the controller modes and the state layout; :class:`SimOptions` mirrors its
options struct.  The shared library is built on first use from the generated
sources (controller, dynamics, engine) and cached by their content hash; it is
loaded only when its bytes match the sha256 recorded at build (a damaged one is
rebuilt), and threads or processes building it at once wait for one build.
"""
from __future__ import annotations

import ctypes
import math
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from sdt_sym.runtime.build import C_FLAGS, BuildError, compile_cached, compiler, dynamics_sources

__all__ = ["Engine", "SimOptions", "SimulationError", "SimulationResult", "engine_for"]

PLANTS = {"lti": 0, "nonlinear": 1}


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


@dataclass(frozen=True)
class SimOptions:
    """One simulation run (see ``<name>_sim.h``).

    ``plant``: ``"lti"`` (eq. 5 per joint at ``jeff``) or ``"nonlinear"`` (the coupled
    chain, rotors reflected, link masses times ``mass_scale``).  ``continuous``: the
    PD law at every RK4 stage on the linearly interpolated reference (the paper's
    Simulink models); else the generated controller once per period, its torque held.
    ``amplitude``, ``omega_d``: the plant's load error ``T^_L (1 + A sin(omega_d t))``.
    ``saturation``: clip at the model's rated torques.  ``counts_per_rev``: motor
    encoder resolution (discrete controller only; 0 = exact).  ``omega_s``,
    ``zeta_s``, ``phi``: a structural mode per joint on the LTI plant (0 = rigid).
    ``plant_engine``: the :func:`engine_for` of another generated model with the same
    joints, whose chain is the plant (a payload, other mass properties) while this
    model's controller and T^_L drive it.
    """

    plant: str = "lti"
    continuous: bool = True
    substeps: int = 1
    load: bool = True
    jeff: tuple[float, ...] | None = None
    amplitude: float = 0.0
    omega_d: float = 0.0
    mass_scale: float = 1.0
    saturation: bool = False
    counts_per_rev: float = 0.0
    omega_s: float = 0.0
    zeta_s: float = 0.02
    phi: float = 0.5
    plant_engine: Engine | None = None      # nonlinear: another model's plant (same joints)

    def check(self, n: int) -> None:
        problems = []
        if self.plant not in PLANTS:
            problems.append(f"plant must be 'lti' or 'nonlinear', not {self.plant!r}")
        if self.plant == "lti" and (self.jeff is None or len(self.jeff) != n
                                    or not all(math.isfinite(j) and j > 0 for j in self.jeff)):
            problems.append(f"the LTI plant needs {n} positive effective inertias (jeff)")
        if not (isinstance(self.substeps, int) and self.substeps >= 1):
            problems.append(f"substeps must be an integer >= 1, not {self.substeps!r}")
        if not (math.isfinite(self.mass_scale) and self.mass_scale > 0):
            problems.append(f"mass_scale must be positive, not {self.mass_scale!r}")
        if self.plant == "lti" and self.mass_scale != 1.0:
            problems.append("mass_scale applies to the nonlinear plant only")
        if not (math.isfinite(self.counts_per_rev) and self.counts_per_rev >= 0):
            problems.append(f"counts_per_rev must be >= 0, not {self.counts_per_rev!r}")
        if self.counts_per_rev and self.continuous:
            problems.append("encoder quantisation needs the discrete controller (continuous=False)")
        if self.omega_s:
            if self.plant != "lti":
                problems.append("the structural mode is modelled on the LTI plant only")
            if not (self.omega_s > 0 and 0 < self.phi < 1 and self.zeta_s >= 0):
                problems.append("structural mode: omega_s > 0, 0 < phi < 1 and zeta_s >= 0 are needed")
        if self.plant_engine is not None:
            if self.plant != "nonlinear":
                problems.append("a plant model applies to the nonlinear plant only")
            if self.mass_scale != 1.0:
                problems.append("give either a plant model or a mass scale, not both")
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


#: The engine's negative return codes (``<name>_sim.h``), in words.
_FAILURES = {-1: "bad input (a non-finite or non-increasing reference sample, or a bad option)",
             -2: "a generated dynamics function failed", -3: "the closed loop diverged"}
_dp = ctypes.POINTER(ctypes.c_double)
PLANT_FN = ctypes.CFUNCTYPE(ctypes.c_int, _dp, _dp, _dp, _dp)


def _structs(n: int):
    vec = ctypes.c_double * n

    class Config(ctypes.Structure):
        _fields_ = [("kp", vec), ("kd", vec), ("rated_torque", vec), ("gear_ratio", vec), ("feedforward", ctypes.c_int)]

    class Options(ctypes.Structure):
        _fields_ = [("plant", ctypes.c_int), ("continuous", ctypes.c_int), ("substeps", ctypes.c_int),
                    ("load", ctypes.c_int), ("jeff", vec), ("amplitude", ctypes.c_double),
                    ("omega_d", ctypes.c_double), ("mass_scale", ctypes.c_double),
                    ("counts_per_rev", ctypes.c_double), ("omega_s", ctypes.c_double),
                    ("zeta_s", ctypes.c_double), ("phi", ctypes.c_double), ("plant_dynamics", PLANT_FN)]

    return Config, Options


def build_engine(gen_dir: Path, name: str) -> Path:
    """Build (or find in the cache) ``lib<name>_sim.so`` from the generated sources: a
    file that matches its sha256 record (see :mod:`sdt_sym.runtime.build`)."""
    if compiler() is None:
        raise BuildError("no C compiler found (set CC or install gcc): the simulation engine is compiled C")
    gen_dir = Path(gen_dir).resolve()
    srcs = [gen_dir / f"{name}_{part}.c" for part in ("sim", "controller")] + dynamics_sources(gen_dir, name)
    heads = [gen_dir / f"{name}_{part}.h" for part in ("sim", "controller", "dynamics")]
    flags = C_FLAGS + [f"-I{gen_dir}"]
    try:         # calls inside the library need not go through the PLT: about 15 % faster
        return compile_cached(name, "sim", srcs, heads, f"lib{name}_sim.so",
                              flags + ["-fno-semantic-interposition"], shared=True)
    except BuildError:
        return compile_cached(name, "sim", srcs, heads, f"lib{name}_sim.so", flags, shared=True)


class Engine:
    """The compiled closed loop of one generated model."""

    def __init__(self, gen_dir: Path, name: str, joint_names: tuple[str, ...]):
        self._bind(build_engine(gen_dir, name), name, joint_names)

    @classmethod
    def from_library(cls, library: Path, name: str, joint_names: tuple[str, ...]) -> Engine:
        """The engine of an already built ``lib<name>_sim.so`` (a copy shipped to a worker
        that has neither the generated sources nor a compiler)."""
        self = cls.__new__(cls)
        self._bind(Path(library), name, joint_names)
        return self

    def _bind(self, library: Path, name: str, joint_names: tuple[str, ...]) -> None:
        self.name, self.n, self.joint_names = name, len(joint_names), tuple(joint_names)
        self.library = library
        self._lib = ctypes.CDLL(str(self.library))
        self._Config, self._Options = _structs(self.n)
        self._default = self._Config.in_dll(self._lib, f"{name}_default_config")
        self._fn = getattr(self._lib, f"{name}_simulate")
        self._fn.restype = ctypes.c_int
        #: this model's plant, for another model's engine (``SimOptions.plant_engine``)
        self.plant_function = ctypes.cast(getattr(self._lib, f"{name}_motor_forward_dynamics"), PLANT_FN)

    def run(self, traj, kp, kd, feedforward: int, options: SimOptions, state=None, chunk: int | None = None,
            progress=None) -> EngineRun:
        """Simulate the closed loop over a sampled reference (``t, q, qd, qdd``).

        ``feedforward``: 0 PD alone, 1 PD + T^_L (the paper's computed torque), 2 PD +
        the whole inverse dynamics (T^_L + J_eff r qdd_ref).

        ``state``: the initial state (5, n); default: at rest on the reference's first
        sample.  ``chunk``: periods per C call (for ``progress(fraction)``).
        """
        n = self.n
        options.check(n)
        t = np.ascontiguousarray(traj.t, dtype=float)
        Q, QD, QDD = (np.ascontiguousarray(a, dtype=float) for a in (traj.q, traj.qd, traj.qdd))
        K = len(t)
        if K < 2 or any(a.shape != (K, n) for a in (Q, QD, QDD)):
            raise SimulationError(f"{self.name}: the reference needs >= 2 samples of {n} joints")
        kp, kd = np.asarray(kp, dtype=float), np.asarray(kd, dtype=float)
        if kp.shape != (n,) or kd.shape != (n,) or not (np.all(np.isfinite(kp)) and np.all(np.isfinite(kd))):
            raise SimulationError(f"{self.name}: gains must be {n} finite numbers each")
        cfg = self._Config()
        ctypes.memmove(ctypes.byref(cfg), ctypes.byref(self._default), ctypes.sizeof(cfg))
        if int(feedforward) not in (0, 1, 2):
            raise SimulationError(f"{self.name}: feedforward must be 0, 1 (T^_L) or 2 (inverse dynamics)")
        cfg.kp[:], cfg.kd[:], cfg.feedforward = list(kp), list(kd), int(feedforward)
        if not options.saturation:
            cfg.rated_torque[:] = [0.0] * n
        plant = options.plant_engine
        if plant is not None and (plant.n != n or plant.joint_names != self.joint_names):
            raise SimulationError(f"plant model {plant.name} has joints {', '.join(plant.joint_names)}; the "
                                  f"controller's model {self.name} has {', '.join(self.joint_names)}")
        opt = self._Options(PLANTS[options.plant], int(options.continuous), options.substeps, int(options.load),
                            (ctypes.c_double * n)(*(options.jeff or [1.0] * n)), options.amplitude, options.omega_d,
                            options.mass_scale, options.counts_per_rev, options.omega_s, options.zeta_s, options.phi,
                            plant.plant_function if plant is not None else PLANT_FN())
        if state is None:
            state = np.vstack([Q[0], QD[0], Q[0], QD[0], np.full(n, np.nan)])
        state = np.array(state, dtype=float).reshape(5, n).copy()
        err, tau = np.empty((K - 1, n)), np.empty((K - 1, n))
        sat = np.zeros(K - 1, dtype=np.intc)
        where = ctypes.c_long(0)
        step = max(1, int(chunk or K))
        t0 = time.perf_counter()
        for a in range(0, K - 1, step):
            b = min(K - 1, a + step)                   # periods a .. b-1 use samples a .. b
            rc = self._fn(ctypes.byref(cfg), ctypes.byref(opt), ctypes.c_long(b - a + 1),
                          t[a:].ctypes.data_as(_dp), Q[a:].ctypes.data_as(_dp), QD[a:].ctypes.data_as(_dp),
                          QDD[a:].ctypes.data_as(_dp), state.ctypes.data_as(_dp), err[a:].ctypes.data_as(_dp),
                          tau[a:].ctypes.data_as(_dp), sat[a:].ctypes.data_as(ctypes.POINTER(ctypes.c_int)),
                          ctypes.byref(where))
            if rc != 0:
                i = a + where.value
                what = _FAILURES.get(rc, f"code {rc}")
                raise SimulationError(f"{self.name}: {what} at t = {t[min(i, K - 1)]:.4f} s (sample {i})")
            if progress:
                progress(b / (K - 1))
        seconds = time.perf_counter() - t0
        return EngineRun(t[1:], err, tau, sat.astype(int), q_ref=Q[1:], state=state, seconds=seconds)


_ENGINES: dict[tuple, Engine] = {}
_ENGINES_LOCK = threading.Lock()


def engine_for(dyn) -> Engine:
    """The engine of a loaded :class:`~sdt_sym.runtime.loader.GeneratedDynamics`, one per
    process and generated folder (threads asking at once share one)."""
    key = (str(Path(dyn.directory).resolve()), dyn.manifest["files"].get(f"{dyn.name}_sim.c"))
    with _ENGINES_LOCK:
        if key not in _ENGINES:
            if f"{dyn.name}_sim.c" not in dyn.manifest["files"]:
                raise SimulationError(f"{dyn.directory}: no {dyn.name}_sim.c; rerun `sdt-gen --model {dyn.name}`")
            _ENGINES[key] = Engine(dyn.directory, dyn.name, dyn.joint_names)
        return _ENGINES[key]


