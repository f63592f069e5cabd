"""Load a generated model's functions: compiled C through a thin binding.

``load_dynamics("sdt")`` finds the generated folder of the model ``sdt`` (see
:func:`find_generated`), checks its files against the manifest, builds the
CPython extension on first use (cached by content hash, checked against its
sha256 before every load) and returns an object whose methods call the C
directly: one sample ``(n,)`` or a batch ``(N, n)`` looped in C.  Without a C
compiler it falls back to the serialized CasADi functions (about 35 us a call)
with a warning.

The runtime never imports SymPy for a folder that is already generated; only
:func:`dynamics_for` does, to generate a model it has not seen.
"""
from __future__ import annotations

import hashlib
import importlib.util
import json
import re
import shutil
import threading
import warnings
from importlib import resources
from pathlib import Path

import numpy as np

from ..codegen.build import (BuildError, CacheError, build_extension, build_lock, cache_root, compiler,
                             open_regular)

__all__ = ["GeneratedDynamics", "GeneratedCodeError", "dynamics_for", "find_generated", "load_dynamics"]

_PACKAGE = Path(__file__).resolve().parents[1]
#: The source checkout the package runs from (pyproject.toml beside the package), if any.
_CHECKOUT = _PACKAGE.parent if (_PACKAGE.parent / "pyproject.toml").is_file() else None
_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")
_MAX_MANIFEST_BYTES = 16 << 20


class GeneratedCodeError(RuntimeError):
    """The generated folder is missing or inconsistent with its manifest."""


def _cache_entry(name: str, sha256: str) -> Path:
    """Where :func:`dynamics_for` generates a model it found nowhere else."""
    return cache_root() / "generated" / f"{name}-{sha256[:16]}"


def _bundled_sha256(name: str) -> str | None:
    f = resources.files("sdt_sym") / "models" / f"{name}.toml"
    return hashlib.sha256(f.read_bytes()).hexdigest() if f.is_file() else None


def find_generated(name_or_dir: str | Path) -> Path:
    """The generated folder of a model name, or a folder given by path.

    Lookup order: an explicit path, then the checkout's ``generated/``, then the
    cache of :func:`dynamics_for`.  A :class:`~pathlib.Path`, or a string that is
    not a bare model name (anything but letters, digits and underscores, e.g.
    ``"./generated/sdt"``), names the folder itself.  A bare name such as ``"sdt"``
    is looked up, in this order:

    1. ``generated/<name>`` of the source checkout the package runs from (the
       committed code of the bundled models; an installed package has none);
    2. for a bundled model, the cache folder that :func:`dynamics_for` generates
       from the bundled model file as it is now (``<cache>/generated/<name>-<sha>``).

    The working folder is never searched for a bare name: a ``generated/`` planted
    there would be compiled and run.  Load such a folder by its path.
    """
    if isinstance(name_or_dir, Path) or not _NAME.match(str(name_or_dir)):
        p = Path(name_or_dir)
        if not (p / "manifest.json").exists():
            raise GeneratedCodeError(f"{p}: no manifest.json; not a folder written by `sdt-gen`")
        return p
    name = str(name_or_dir)
    if _CHECKOUT is not None and (_CHECKOUT / "generated" / name / "manifest.json").is_file():
        return _CHECKOUT / "generated" / name
    sha = _bundled_sha256(name)
    if sha is not None:
        try:
            entry = _cache_entry(name, sha)
        except CacheError:
            entry = None
        if entry is not None and (entry / "manifest.json").is_file():
            return entry
    where = f"{_CHECKOUT / 'generated'} or the cache" if _CHECKOUT is not None else "the cache"
    raise GeneratedCodeError(f"no generated code for {name!r} in {where}: give its folder's path "
                             f"(e.g. './generated/{name}') or use dynamics_for(load_model({name!r}))")


def _read_manifest(gen_dir: Path) -> dict:
    try:
        with open_regular(gen_dir / "manifest.json") as fh:
            raw = fh.read(_MAX_MANIFEST_BYTES + 1)
        if len(raw) > _MAX_MANIFEST_BYTES:
            raise ValueError(f"larger than {_MAX_MANIFEST_BYTES} bytes")
        manifest = json.loads(raw)
        name, files = manifest["model"], manifest["files"]
        if not (isinstance(name, str) and _NAME.match(name)):
            raise ValueError(f"model {name!r} is not a name")
        if not (isinstance(manifest["dof"], int) and isinstance(manifest["functions"], dict)
                and isinstance(files, dict) and all(isinstance(fn, str) and "/" not in fn and fn not in ("", ".", "..")
                                                    and isinstance(d, str) for fn, d in files.items())):
            raise ValueError("dof, functions or files are malformed")
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise GeneratedCodeError(f"{gen_dir}/manifest.json: cannot read it ({exc})") from None
    for fn, digest in files.items():
        path = gen_dir / fn
        try:
            with open_regular(path) as fh:
                same = hashlib.file_digest(fh, "sha256").hexdigest() == digest
        except OSError:
            same = False
        if not same:
            raise GeneratedCodeError(f"{path}: changed since generation (manifest hash differs); "
                                     f"rerun `sdt-gen --model {name}`")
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


_MODULES: dict[str, object] = {}
_MODULES_LOCK = threading.Lock()


def _import_extension(so: Path, name: str):
    """Import a built extension once per process (threads share the module)."""
    with _MODULES_LOCK:
        if str(so) not in _MODULES:
            spec = importlib.util.spec_from_file_location(f"_{name}_ext", so)
            module = importlib.util.module_from_spec(spec)
            spec.loader.exec_module(module)
            _MODULES[str(so)] = module
        return _MODULES[str(so)]


def load_dynamics(name_or_dir: str | Path, backend: str = "auto") -> GeneratedDynamics:
    """Load generated dynamics by model name or folder.

    Parameters
    ----------
    name_or_dir : str or Path
        A bare model name (``"sdt"``) is looked up in the checkout's ``generated/``,
        then in the cache of :func:`dynamics_for`, never in the working folder; a
        path (a ``Path``, or a string with a ``/``) names the folder itself.  See
        :func:`find_generated`.
    backend : {"auto", "c", "casadi"}
        ``"auto"`` uses the compiled C and falls back to CasADi, with a warning,
        when no C compiler is available or the build fails (an unusable cache folder
        included; the warning says why).  ``"c"`` raises the
        :class:`~sdt_sym.codegen.build.BuildError` instead.
    """
    if backend not in ("auto", "c", "casadi"):
        raise ValueError(f"backend must be 'auto', 'c' or 'casadi', not {backend!r}")
    gen_dir = find_generated(name_or_dir)
    manifest = _read_manifest(gen_dir)
    name = manifest["model"]
    if backend in ("auto", "c"):
        if compiler() is None and backend == "auto":
            warnings.warn(f"{name}: no C compiler found; using the serialized CasADi functions "
                          f"(about 35 us a call). Install gcc or set CC for the compiled C.", stacklevel=2)
        else:
            try:
                so = build_extension(gen_dir, name)
            except BuildError as exc:
                if backend == "c":
                    raise
                warnings.warn(f"{name}: building the C failed ({exc}); using the CasADi functions", stacklevel=2)
            else:
                return GeneratedDynamics(gen_dir, manifest, "c", _import_extension(so, name))
    return GeneratedDynamics(gen_dir, manifest, "casadi", _CasadiFallback(gen_dir, manifest))


def _made_from(gen_dir: Path, sha256: str) -> bool:
    """Whether ``gen_dir`` is intact and was generated from the model file ``sha256``."""
    try:
        return _read_manifest(gen_dir).get("model_sha256") == sha256
    except GeneratedCodeError:
        return False


def dynamics_for(model) -> GeneratedDynamics:
    """Compiled dynamics of a model: the folder :func:`find_generated` gives for its
    name when that was made from the same model file (same sha256), else generated
    once into ``<cache>/generated/<name>-<sha>``.  Generating takes a lock, so
    concurrent callers generate it once; a damaged cache folder is generated anew."""
    try:
        gen = find_generated(model.name)
    except GeneratedCodeError:
        gen = None
    if gen is not None and _made_from(gen, model.sha256):
        return load_dynamics(gen)
    out = _cache_entry(model.name, model.sha256)
    if not _made_from(out, model.sha256):
        from ..codegen.build import _make_folder
        from ..codegen.emit import OutputError, render, write_output

        _make_folder(out.parent)
        with build_lock(out.parent / f".{out.name}.lock"):
            if not _made_from(out, model.sha256):
                files = render(model)
                try:
                    if out.is_symlink() or out.is_file():      # the cache's own folder: not the user's
                        out.unlink()
                    elif out.is_dir() and not (out / "manifest.json").is_file():
                        shutil.rmtree(out)
                    write_output(files, out)
                except (OSError, OutputError) as exc:
                    raise CacheError(f"build cache {out.parent}: cannot write {out.name} "
                                     f"({getattr(exc, 'strerror', None) or exc})") from None
    return load_dynamics(out)
