"""Load a generated model's functions: compiled C through a thin binding.

``load_dynamics("sdt")`` finds ``generated/sdt``, checks its files against the
manifest, builds the CPython extension on first use (cached by content hash) and
returns an object whose methods call the C directly: one sample ``(n,)`` or a
batch ``(N, n)`` looped in C.  Without a C compiler it falls back to the
serialized CasADi functions (about 35 us a call) with a warning.

The runtime never imports SymPy.
"""
from __future__ import annotations

import hashlib
import importlib.util
import json
import warnings
from pathlib import Path

import numpy as np

from ..codegen.build import BuildError, build_extension, compiler

__all__ = ["GeneratedDynamics", "GeneratedCodeError", "dynamics_for", "find_generated", "load_dynamics"]

_REPO = Path(__file__).resolve().parents[2]


class GeneratedCodeError(RuntimeError):
    """The generated folder is missing or inconsistent with its manifest."""


def find_generated(name_or_dir: str | Path) -> Path:
    """A generated folder by path, or ``generated/<name>`` in the working folder or checkout."""
    p = Path(name_or_dir)
    if p.is_dir():
        return p
    for root in (Path.cwd() / "generated", _REPO / "generated"):
        if (root / str(name_or_dir) / "manifest.json").is_file():
            return root / str(name_or_dir)
    raise GeneratedCodeError(f"no generated code for {str(name_or_dir)!r}: run `sdt-gen --model {name_or_dir}`")


def _read_manifest(gen_dir: Path) -> dict:
    try:
        manifest = json.loads((gen_dir / "manifest.json").read_text())
    except (OSError, ValueError) as exc:
        raise GeneratedCodeError(f"{gen_dir}/manifest.json: cannot read it ({exc})") from None
    for fn, digest in manifest["files"].items():
        path = gen_dir / fn
        if not path.is_file() or hashlib.sha256(path.read_bytes()).hexdigest() != digest:
            raise GeneratedCodeError(f"{path}: changed since generation (manifest hash differs); "
                                     f"rerun `sdt-gen --model {manifest['model']}`")
    return manifest


class _CasadiFallback:
    """Serialized CasADi functions with the binding's shapes and checks."""

    def __init__(self, gen_dir: Path, manifest: dict):
        import casadi as ca

        text = (gen_dir / f"{manifest['model']}_functions.casadi").read_text().strip()
        des = ca.StringDeserializer(text)
        by_name = {}
        for _ in manifest["functions"]:
            f = des.unpack()
            by_name[f.name()] = f
        prefix = f"{manifest['model']}_cs_"
        self.functions = {key: by_name[prefix + key] for key in manifest["functions"]}
        self.manifest = manifest

    def make(self, key: str):
        f = self.functions[key]
        spec = self.manifest["functions"][key]
        in_names = list(spec["inputs"])
        out_shapes = [tuple(s) for s in spec["outputs"].values()]
        n = self.manifest["dof"]
        model = self.manifest["model"]

        def call(*args):
            if len(args) != len(in_names):
                raise TypeError(f"{model}.{key}() takes {len(in_names)} arguments ({len(args)} given)")
            arrs = [np.ascontiguousarray(a, dtype=float) for a in args]
            batched = arrs[0].ndim == 2
            for nm, a in zip(in_names, arrs):
                if not ((a.ndim == 1 and a.shape[0] == n) or (a.ndim == 2 and a.shape[1] == n)):
                    raise ValueError(f"{model}.{key}: {nm} must have shape ({n},) or (N, {n}), got {a.shape}")
                if (a.ndim == 2) != batched or (batched and a.shape[0] != arrs[0].shape[0]):
                    raise ValueError(f"{model}.{key}: {nm} does not match {in_names[0]} in shape")
                bad = np.argwhere(~np.isfinite(a))
                if bad.size:
                    idx = ", ".join(str(int(i)) for i in bad[0])
                    raise ValueError(f"{model}.{key}: {nm}[{idx}] is not finite ({a[tuple(bad[0])]})")
            if batched:
                N = arrs[0].shape[0]
                res = f.map(N)(*[a.T for a in arrs])
                res = res if isinstance(res, tuple) else (res,)
                outs = [np.asarray(r).T.reshape((N,) + s) for r, s in zip(res, out_shapes)]
            else:
                res = f(*arrs)
                res = res if isinstance(res, tuple) else (res,)
                outs = [np.asarray(r).reshape(s) for r, s in zip(res, out_shapes)]
            return outs[0] if len(outs) == 1 else tuple(outs)

        call.__name__ = key
        call.__doc__ = f.__doc__
        return call


class GeneratedDynamics:
    """The generated functions of one model.

    Methods take numpy arrays of shape ``(n,)`` (one sample) or ``(N, n)`` (a batch)
    and return the matching shapes:

    ``inverse_dynamics(q, qd, qdd)``, ``mass_matrix(q)`` (n, n),
    ``coriolis_coefficients(q)`` (n, n, n), ``velocity_terms(q, qd)``,
    ``gravity_torques(q)``, ``forward_dynamics(q, qd, tau)``,
    ``motor_forward_dynamics(q, qd, tau_m)`` (rotors reflected), ``drive_terms(q, qd)``
    -> (D, h + g), ``load_torque(q, qd, qdd)`` (eq. 3, motor side), ``effective_inertia(q)``
    (eq. 4, motor side) and ``point(name, q, qd, qdd) -> (pos, vel, acc)``.
    """

    def __init__(self, gen_dir: Path, manifest: dict, backend: str, impl):
        self.directory = gen_dir
        self.manifest = manifest
        self.name: str = manifest["model"]
        self.n: int = manifest["dof"]
        self.joint_names: tuple[str, ...] = tuple(manifest["joints"])
        self.point_names: tuple[str, ...] = tuple(manifest["points"])
        self.backend = backend
        for key in manifest["functions"]:
            # bound straight to the C entry point: no Python frame per call
            setattr(self, key, getattr(impl, key) if backend == "c" else impl.make(key))

    def point(self, name: str, q, qd, qdd):
        """Base-frame position [m], velocity [m/s] and acceleration [m/s^2] of a named point."""
        if name not in self.point_names:
            raise KeyError(f"{self.name}: no point {name!r}; points are {', '.join(self.point_names) or 'none'}")
        return getattr(self, f"point_{name}")(q, qd, qdd)

    def __repr__(self) -> str:
        return f"<GeneratedDynamics {self.name} ({self.n} DoF, {self.backend}) from {self.directory}>"


def load_dynamics(name_or_dir: str | Path, backend: str = "auto") -> GeneratedDynamics:
    """Load generated dynamics by model name or folder.

    Parameters
    ----------
    name_or_dir : str or Path
        ``"sdt"`` finds ``generated/sdt``; a path names the folder itself.
    backend : {"auto", "c", "casadi"}
        ``"auto"`` uses the compiled C and falls back to CasADi, with a warning,
        when no C compiler is available.
    """
    gen_dir = find_generated(name_or_dir)
    manifest = _read_manifest(gen_dir)
    name = manifest["model"]
    if backend not in ("auto", "c", "casadi"):
        raise ValueError(f"backend must be 'auto', 'c' or 'casadi', not {backend!r}")
    if backend in ("auto", "c"):
        if compiler() is None and backend == "auto":
            warnings.warn(f"{name}: no C compiler found; using the serialized CasADi functions "
                          f"(about 35 us a call). Install gcc or set CC for the compiled C.", stacklevel=2)
        else:
            try:
                so = build_extension(gen_dir, name)
            except BuildError:
                if backend == "c":
                    raise
                warnings.warn(f"{name}: building the C failed; using the CasADi functions", stacklevel=2)
            else:
                spec = importlib.util.spec_from_file_location(f"_{name}_ext", so)
                module = importlib.util.module_from_spec(spec)
                spec.loader.exec_module(module)
                return GeneratedDynamics(gen_dir, manifest, "c", module)
    return GeneratedDynamics(gen_dir, manifest, "casadi", _CasadiFallback(gen_dir, manifest))


def dynamics_for(model) -> GeneratedDynamics:
    """Compiled dynamics of a model: its ``generated/<name>`` when that was made from
    the same model file (same sha256), else generated once into the cache."""
    from ..codegen.build import cache_root

    try:
        gen = find_generated(model.name)
        if json.loads((gen / "manifest.json").read_text()).get("model_sha256") == model.sha256:
            return load_dynamics(gen)
    except GeneratedCodeError:
        pass
    from ..codegen.emit import render, write_output

    out = cache_root() / "generated" / f"{model.name}-{model.sha256[:16]}"
    if not (out / "manifest.json").is_file():
        write_output(render(model), out)
    return load_dynamics(out)
