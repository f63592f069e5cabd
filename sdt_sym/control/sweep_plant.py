"""A nonlinear plant whose link inertial parameters are inputs, for parameter studies.

The generated plant (``<name>_motor_forward_dynamics``) has the model's masses and
inertias compiled in; a study that varies them per sample would have to generate
and compile a model per sample.  Eq. (1) is linear in the ten inertial parameters
of each body, ``(m, h = m c, I)`` about the joint frame's origin, so the same
recursions (:mod:`sdt_sym.codegen.trace`: composite rigid bodies for D, Newton-Euler
for h + g, ``L D L^T``) traced with those parameters as CasADi symbols give one
function for every sample::

    (D(q; p) + diag(J_m r^2)) qdd + h(q, qd; p) + g(q; p) + diag(B r^2) qd = r tau_m

It is emitted as C, compiled once into the cache beside a two-function shim in
the form of ``<name>_plant_fn`` (``<name>_sim.h``), with the parameters in a static
array set by ``<name>_sweep_set_params`` before each run: one parameter set per
process at a time, which is how the sweep's worker processes run (one thread each).
"""
from __future__ import annotations

import ctypes
import dataclasses
import hashlib
import os
from pathlib import Path

import numpy as np

from sdt_sym.version import require
from sdt_sym.model.robot import RobotModel, with_payload

__all__ = ["PARAMS_PER_LINK", "ParametricPlant", "body_parameters", "build_plant_library", "perturbed_model"]

#: m, h_x, h_y, h_z, I_xx, I_yy, I_zz, I_xy, I_xz, I_yz (about the joint frame's origin, its axes)
PARAMS_PER_LINK = 10


def link_placements(model: RobotModel) -> list:
    """Each link frame's placement in its joint frame (what :func:`body_parameters` needs
    of the kinematics; the same for every mass property, so computed once a study)."""
    from sdt_sym.codegen.trace import Trace

    return Trace(model).post


def body_parameters(model: RobotModel, posts=None) -> np.ndarray:
    """The plant's parameter vector (``PARAMS_PER_LINK`` per link) of a model's links;
    ``posts``: its :func:`link_placements`, if known."""
    from sdt_sym.codegen.trace import bodies

    out = []
    for b in bodies(model, posts if posts is not None else link_placements(model)):
        I = b.I
        out.extend([b.m, *b.h, I[0][0], I[1][1], I[2][2], I[0][1], I[0][2], I[1][2]])
    return np.array(out, dtype=float)


def perturbed_model(model: RobotModel, mass: dict[str, float], inertia: dict[str, float],
                    payload_link: str | None = None, payload_mass: float = 0.0,
                    payload_position=(0.0, 0.0, 0.0)) -> RobotModel:
    """The model with link ``k``'s mass times ``mass[k]`` (centre of mass kept), its
    inertia about the centre of mass times ``inertia[k]`` (factors default to 1), and a
    point mass ``payload_mass`` at ``payload_position`` in ``payload_link``'s frame."""
    joints = []
    for j in model.joints:
        sm, si = float(mass.get(j.name, 1.0)), float(inertia.get(j.name, 1.0))
        link = j.link
        if sm != 1.0 or si != 1.0:
            link = dataclasses.replace(link, mass=link.mass * sm,
                                       inertia=tuple(tuple(si * x for x in row) for row in link.inertia))
        joints.append(dataclasses.replace(j, link=link))
    out = dataclasses.replace(model, joints=tuple(joints))
    if payload_mass > 0:
        out = with_payload(out, payload_link, payload_mass, payload_position, name=model.name)
    return out


def _trace_function(model: RobotModel):
    require("gen", "casadi", needed_for="the parametric plant of a sweep")
    import casadi as ca

    from sdt_sym.codegen.trace import Body, Trace, ldlt_solve

    n = model.n
    tr = Trace(model)
    p = ca.SX.sym("p", PARAMS_PER_LINK * n)
    bodies = []
    for k in range(n):
        v = [p[PARAMS_PER_LINK * k + i] for i in range(PARAMS_PER_LINK)]
        bodies.append(Body(v[0], [v[1], v[2], v[3]], [[v[4], v[7], v[8]], [v[7], v[5], v[9]], [v[8], v[9], v[6]]]))
    tr.bodies = bodies
    q, qd, taum = (ca.SX.sym(s, n) for s in ("q", "qd", "tau_m"))
    T = tr.joint_transforms(q)
    M = tr.crba(q, T=T)
    bias = tr.rnea(q, qd, None, T=T)
    r = [j.actuator.gear_ratio for j in model.joints]
    jm = [j.actuator.rotor_inertia for j in model.joints]
    bm = [j.actuator.viscous_friction for j in model.joints]
    Mp = [[M[i][k] + (jm[i] * r[i] ** 2 if i == k else 0.0) for k in range(n)] for i in range(n)]
    qdd = ldlt_solve(Mp, [r[k] * taum[k] - bm[k] * r[k] ** 2 * qd[k] - bias[k] for k in range(n)])
    out = ca.vertcat(*[ca.SX(x) if not isinstance(x, ca.SX) else x for x in qdd])
    return ca.Function(f"{model.name}_sweep_plant_cs", [q, qd, taum, p], [ca.densify(ca.cse(out))],
                       ["q", "qd", "tau_m", "p"], ["qdd"])


def plant_source(model: RobotModel) -> str:
    """C source of the parametric plant and its shim (deterministic for a model)."""
    import tempfile

    f = _trace_function(model)
    name, n = model.name, model.n
    with tempfile.TemporaryDirectory() as tmp:
        fn = f"{name}_sweep_plant_cs.c"
        cwd = os.getcwd()
        try:
            os.chdir(tmp)                    # CasADi writes into the working folder
            f.generate(fn, {"with_header": False, "casadi_real": "double"})
        finally:
            os.chdir(cwd)
        body = (Path(tmp) / fn).read_text()
    np_ = PARAMS_PER_LINK * n
    shim = f"""
/* Parametric plant for parameter studies: the parameters live here, one set per process. */
static double {name}_sweep_params[{np_}];
static casadi_int {name}_sweep_iw[{f.sz_iw() + 1}];
static double {name}_sweep_w[{f.sz_w() + 1}];

CASADI_SYMBOL_EXPORT void {name}_sweep_set_params(const double *p) {{
  int i;
  for (i = 0; i < {np_}; ++i) {name}_sweep_params[i] = p[i];
}}

CASADI_SYMBOL_EXPORT int {name}_sweep_plant(const double *q, const double *qd, const double *tau_m, double *qdd) {{
  const double *arg[4];
  double *res[1];
  arg[0] = q; arg[1] = qd; arg[2] = tau_m; arg[3] = {name}_sweep_params;
  res[0] = qdd;
  return {name}_sweep_plant_cs(arg, res, {name}_sweep_iw, {name}_sweep_w, 0);
}}
"""
    return f"/* {model.name}: {model.n} links, {np_} inertial parameters (sdt_sym.control.sweep_plant) */\n" + body + shim


def build_plant_library(model: RobotModel) -> Path:
    """Compile (or find in the cache) ``lib<name>_sweep_plant.so`` for a model."""
    from sdt_sym.runtime.build import cache_root, compile_cached

    src_text = plant_source(model)
    key = hashlib.sha256(src_text.encode()).hexdigest()[:20]
    src = cache_root() / f"{model.name}-sweep-src-{key}" / f"{model.name}_sweep_plant.c"
    if not src.is_file():
        src.parent.mkdir(parents=True, exist_ok=True)
        tmp = src.with_name(f".{src.name}.{os.getpid()}.tmp")
        tmp.write_text(src_text)
        tmp.replace(src)
    # CasADi's generated C is not held to the project's -Werror -pedantic contract
    return compile_cached(model.name, "sweep-plant", [src], [], f"lib{model.name}_sweep_plant.so",
                          ["-std=c99", "-O3", "-fno-semantic-interposition"], shared=True)


class ParametricPlant:
    """The compiled parametric plant; usable as ``SimOptions.plant_engine``."""

    def __init__(self, library: Path, name: str, joint_names: tuple[str, ...]):
        from sdt_sym.runtime.engine import PLANT_FN

        self.name, self.joint_names, self.n = name, tuple(joint_names), len(joint_names)
        self.library = Path(library)
        self._lib = ctypes.CDLL(str(self.library))
        self._set = getattr(self._lib, f"{name}_sweep_set_params")
        self._set.restype = None
        self.plant_function = ctypes.cast(getattr(self._lib, f"{name}_sweep_plant"), PLANT_FN)
        self._params = np.zeros(PARAMS_PER_LINK * self.n)

    def set_parameters(self, p) -> None:
        p = np.ascontiguousarray(p, dtype=float)
        if p.shape != (PARAMS_PER_LINK * self.n,) or not np.all(np.isfinite(p)):
            raise ValueError(f"{self.name}: the plant needs {PARAMS_PER_LINK * self.n} finite inertial parameters")
        self._params = p
        self._set(p.ctypes.data_as(ctypes.POINTER(ctypes.c_double)))

    def forward_dynamics(self, q, qd, tau_m) -> np.ndarray:
        """qdd at one state with the parameters set last (for checks)."""
        dp = ctypes.POINTER(ctypes.c_double)
        q, qd, tau_m = (np.ascontiguousarray(x, dtype=float) for x in (q, qd, tau_m))
        out = np.empty(self.n)
        rc = self.plant_function(q.ctypes.data_as(dp), qd.ctypes.data_as(dp), tau_m.ctypes.data_as(dp),
                                 out.ctypes.data_as(dp))
        if rc != 0:
            raise ValueError(f"{self.name}: the parametric plant failed (code {rc})")
        return out
