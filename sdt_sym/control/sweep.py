"""``sdt-gen sweep``: run a study's samples on the compiled engine, locally or on a Dask cluster.

The client reads the study (:mod:`sdt_sym.model.study`), samples the references, tunes
the gains per scenario, builds the model's own library once (the engine, and the
parametric plant of :mod:`sdt_sym.control.sweep_plant`), and ships its bytes with the
references to every worker in one object (:class:`Context`).  Samples go out in
batches of ``batch`` (one Dask task each, a bounded number in flight); each
batch's summary comes back to the client, which writes it as one part file
``parts/part-NNNNNN.parquet`` (written beside its name, then renamed).  A run
started again on the same folder reads which parts are whole and computes only the
others; when all are there, ``results.parquet`` (and ``results.csv`` on request)
holds the whole table in sample order.  A worker runs its batch's samples eight at a
time in lockstep (``Engine.run_lanes``: the parametric plant of the eight evaluated
together by its lane kernel), each sample's run equal to the bit to its run alone.

Per sample: the study's parameters, ``max_error`` (rad, the largest over the
joints), per joint ``max_error.<j>``, ``rms_error.<j>`` and ``torque_margin.<j>``
(1 - max |tau_m| / rated torque), ``saturated_periods``, ``diverged``, ``failure``
(the engine's one line, empty when the run finished) and ``engine_seconds``.
"""
from __future__ import annotations

import csv
import hashlib
import io
import json
import math
import os
import sys
import threading
import time
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from sdt_sym.model.study import CONTROLLERS, Study

__all__ = ["Batch", "Context", "SweepError", "batches_of", "prepare", "run_batch", "run_sweep", "read_table"]

#: format of the folder (sweep.json); a folder of another format is refused
FORMAT = 1
PART_GLOB = "part-*.parquet"
#: the names a sweep writes in its folder (each refused when it is a symbolic link)
OWN_NAMES = ("study.toml", "sweep.json", "results.parquet", "results.csv", "parts")


class SweepError(RuntimeError):
    """A sweep could not start or finish; one line.  ``build``: the cause is the compiled library or its
    cache (the CLI's build failure), not the study or the output folder (its bad input)."""

    def __init__(self, message: str, build: bool = False):
        super().__init__(message)
        self.build = build


@dataclass
class Context:
    """What every worker needs, shipped once: the compiled libraries' bytes, the
    references and nominal gains per scenario, and the fixed plant options."""

    name: str
    joint_names: tuple[str, ...]
    rated_torque: np.ndarray
    libraries: dict[str, tuple[str, bytes]]          # kind: (file name, bytes)
    references: dict[str, tuple[np.ndarray, ...]]    # scenario: (t, q, qd, qdd)
    gains: dict[str, tuple[np.ndarray, np.ndarray]]  # scenario: (kp, kd)
    substeps: int = 1
    saturation: bool = True
    key: str = ""                                    # hash of the libraries
    digests: dict[str, str] = field(default_factory=dict)   # kind: sha256 of its bytes, taken on the client

    def __post_init__(self):
        digest = hashlib.sha256()
        for kind in sorted(self.libraries):
            fn, data = self.libraries[kind]
            digest.update(kind.encode() + fn.encode() + data)
            self.digests[kind] = hashlib.sha256(data).hexdigest()
        self.key = digest.hexdigest()[:20]


@dataclass
class Batch:
    """One task: samples ``start .. start + len - 1`` with their engine inputs resolved."""

    index: int
    samples: np.ndarray             # (B,) int64
    body: np.ndarray                # (B, 10 n) plant parameters
    kp: np.ndarray                  # (B, n)
    kd: np.ndarray                  # (B, n)
    feedforward: np.ndarray         # (B,) 0, 1, 2
    amplitude: np.ndarray           # (B,)
    omega_d: np.ndarray             # (B,)
    counts: np.ndarray              # (B,)
    scenario: list[str] = field(default_factory=list)


# ----------------------------------------------------------------------------- client side: inputs
@dataclass
class Prepared:
    study: Study
    model: object
    context: Context
    disturbance: dict[str, tuple[float, float]]      # scenario: (A, omega_d) of the scenario
    posts: list = field(default_factory=list)        # the links' placements (sweep_plant.link_placements)


def prepare(study: Study, log=lambda msg: None) -> Prepared:
    """Load the study's model and motion, tune per scenario, build the libraries once."""
    from sdt_sym.model.robot import load_model
    from sdt_sym.runtime.engine import engine_for
    from sdt_sym.control.generated import dynamics_for
    from sdt_sym.model.motion import SCENARIOS, load_motion, sample
    from sdt_sym.control.tuning import tune

    model = load_model(study.model)
    if model.lowest_natural_frequency is None:
        raise SweepError(f"{model.source}: [structure] lowest_natural_frequency is needed for the gains")
    program = load_motion(study.motion, model.joint_names)
    dyn = dynamics_for(model)
    t0 = time.perf_counter()
    engine = engine_for(dyn)              # the model's own library, which holds the parametric plant too
    log(f"engine and parametric plant {engine.library.name} ready in {time.perf_counter() - t0:.1f} s")
    names = [study.scenario]
    for p in study.parameters:
        if p.name == "scenario":
            names = list(p.values)
    refs, gains, dist = {}, {}, {}
    for sc in names:
        traj = sample(program, model.joint_names, sc)
        rows = tune(dyn.effective_inertia(traj.q), traj.t, model.joint_names, model.lowest_natural_frequency)
        refs[sc] = tuple(np.ascontiguousarray(a, dtype=float) for a in (traj.t, traj.q, traj.qd, traj.qdd))
        gains[sc] = (np.array([r.kp for r in rows]), np.array([r.kd for r in rows]))
        dist[sc] = (SCENARIOS[sc].A, SCENARIOS[sc].omega_d)
    rated = np.array([j.actuator.rated_torque or math.nan for j in model.joints], dtype=float)
    ctx = Context(model.name, model.joint_names, rated,
                  {"engine": (engine.library.name, engine.library.read_bytes())},
                  refs, gains, study.substeps, study.saturation)
    from sdt_sym.control.sweep_plant import link_placements

    return Prepared(study, model, ctx, dist, link_placements(model))


def batches_of(study: Study) -> list[range]:
    return [range(s, min(s + study.batch, study.total)) for s in range(0, study.total, study.batch)]


def parameter_values(study: Study, indices) -> dict[str, np.ndarray]:
    return study.values(np.asarray(indices, dtype=np.int64))


def make_batch(prep: Prepared, index: int, samples: range, vals: dict | None = None) -> Batch:
    """Resolve samples' parameters into engine inputs (the plant's body parameters,
    gains, feedforward, disturbance, encoder)."""
    from sdt_sym.control.sweep_plant import body_parameters, perturbed_model

    study, model, ctx = prep.study, prep.model, prep.context
    idx = np.arange(samples.start, samples.stop, dtype=np.int64)
    vals = parameter_values(study, idx) if vals is None else vals
    B, n = len(idx), model.n
    joints = model.joint_names
    body = np.empty((B, 10 * n))
    kp, kd = np.empty((B, n)), np.empty((B, n))
    ff, amp, wd, counts = np.empty(B, dtype=np.intc), np.empty(B), np.empty(B), np.empty(B)
    scen = []
    for r in range(B):
        v = {k: a[r] for k, a in vals.items()}
        mass = {j: float(v.get("mass", 1.0)) * float(v.get(f"mass.{j}", 1.0)) for j in joints}
        inertia = {j: float(v.get("inertia", 1.0)) * float(v.get(f"inertia.{j}", 1.0)) for j in joints}
        pm = float(v.get("payload.mass", 0.0))
        pos = tuple(float(v.get(f"payload.{a}", 0.0)) for a in "xyz")
        body[r] = body_parameters(perturbed_model(model, mass, inertia, study.payload_link, pm, pos), prep.posts)
        sc = str(v.get("scenario", study.scenario))
        scen.append(sc)
        k0, d0 = ctx.gains[sc]
        kp[r] = k0 * float(v.get("kp_scale", 1.0)) * np.array([float(v.get(f"kp_scale.{j}", 1.0)) for j in joints])
        kd[r] = d0 * float(v.get("kd_scale", 1.0)) * np.array([float(v.get(f"kd_scale.{j}", 1.0)) for j in joints])
        ff[r] = CONTROLLERS[str(v.get("controller", study.mode))]
        a0, w0 = prep.disturbance[sc]
        amp[r] = float(v.get("A", a0 if study.amplitude is None else study.amplitude))
        wd[r] = float(v.get("omega_d", w0 if study.omega_d is None else study.omega_d))
        counts[r] = float(v.get("encoder_counts", study.encoder_counts))
    return Batch(index, idx, body, kp, kd, ff, amp, wd, counts, scen)


# ----------------------------------------------------------------------------- worker side
_LOADED: dict[str, tuple] = {}
#: one batch at a time per process: the runs are CPU-bound (start workers with --nthreads 1,
#: one per core); each sample's parameters travel with its run (ParametricPlant.with_parameters)
_PLANT_LOCK = threading.Lock()
#: Samples of a batch the engine advances together (``Engine.run_lanes``): one AVX-512 vector
#: of the parametric plant's lane kernel.
LOCKSTEP = 8


def _library_file(key: str, fn: str, data: bytes, digest: str) -> Path:
    """The shipped library as a file on this machine, ``<cache>/sweep-libs-<key>/<fn>``
    with its sha256 record ``<fn>.sha256`` as the build cache keeps them
    (:func:`sdt_sym.runtime.build.verified`).  Checked before every load: a missing,
    truncated or altered copy (a same-size one included) is written again from the
    shipped bytes, under the entry's lock; :class:`SweepError` (exit 3) when that
    cannot be done or the shipped bytes themselves differ from the client's sha256."""
    from sdt_sym.runtime.build import CacheError, build_lock, cache_root, verified

    path = cache_root() / f"sweep-libs-{key}" / fn

    def good() -> bool:
        return verified(path) and _file_sha256(path) == digest

    if good():
        return path
    if hashlib.sha256(data).hexdigest() != digest:
        raise SweepError(f"{fn}: the library shipped to this process differs from the client's (sha256); "
                         "not loaded", build=True)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with build_lock(path.parent.parent / f".sweep-libs-{key}.lock"):
            if not good():
                for target, payload in ((path, data), (path.with_name(fn + ".sha256"), f"{digest}  {fn}\n".encode())):
                    _replace(target, payload)
    except (OSError, CacheError) as exc:
        raise SweepError(f"{path}: cannot write the sweep's library copy ({getattr(exc, 'strerror', None) or exc}); "
                         "set SDT_SYM_CACHE to a folder that can be written", build=True) from None
    if not good():
        raise SweepError(f"{path}: the library copy does not match its sha256 after being written; not loaded",
                         build=True)
    return path


def _file_sha256(path: Path) -> str:
    from sdt_sym.runtime.build import open_regular

    with open_regular(path) as fh:
        return hashlib.file_digest(fh, "sha256").hexdigest()


def _replace(target: Path, payload: bytes) -> None:
    """``payload`` into a fresh temporary file beside ``target``, renamed over it (a
    library that is mapped elsewhere keeps its old inode)."""
    import tempfile

    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(payload)
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, 0o644)
        os.replace(tmp, target)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _load(ctx: Context):
    if ctx.key not in _LOADED:
        from sdt_sym.runtime.engine import Engine
        from sdt_sym.control.sweep_plant import ParametricPlant

        files = {kind: _library_file(ctx.key, fn, data, ctx.digests[kind])
                 for kind, (fn, data) in ctx.libraries.items()}
        eng = Engine.from_library(files["engine"], ctx.name, ctx.joint_names)
        plant = ParametricPlant(files["engine"], ctx.name, ctx.joint_names)      # the same library
        _LOADED[ctx.key] = (eng, plant)
    return _LOADED[ctx.key]


def _warm(ctx: Context) -> int:
    _load(ctx)
    return os.getpid()


@dataclass(frozen=True)
class _Ref:
    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray


def run_batch(ctx: Context, batch: Batch) -> dict[str, np.ndarray]:
    """Run a batch's samples; their summaries as columns (numpy arrays, and a list for
    ``failure``).  Runs on a worker; one parameter set at a time per process."""
    with _PLANT_LOCK:
        return _run_batch(ctx, batch)


def _run_batch(ctx: Context, batch: Batch) -> dict[str, np.ndarray]:
    from sdt_sym.model.options import Feedforward, Plant
    from sdt_sym.runtime.engine import SimOptions, SimulationError

    eng, plant = _load(ctx)
    B, n = len(batch.samples), len(ctx.joint_names)
    maxe, rms, margin = np.full((B, n), np.nan), np.full((B, n), np.nan), np.full((B, n), np.nan)
    sat, div, secs = np.zeros(B, dtype=np.int64), np.zeros(B, dtype=bool), np.zeros(B)
    failure = [""] * B
    refs = {sc: _Ref(*arrs) for sc, arrs in ctx.references.items()}
    runs = []
    for r in range(B):
        opt = SimOptions(plant=Plant.NONLINEAR, continuous=False, substeps=ctx.substeps, load=True,
                         amplitude=float(batch.amplitude[r]), omega_d=float(batch.omega_d[r]),
                         saturation=ctx.saturation, counts_per_rev=float(batch.counts[r]),
                         plant_model=plant.with_parameters(batch.body[r]))
        runs.append((refs[batch.scenario[r]], batch.kp[r], batch.kd[r], Feedforward(int(batch.feedforward[r])), opt))
    for g in range(0, B, LOCKSTEP):
        # LOCKSTEP samples advanced together, their plant batched (Engine.run_lanes: each run's
        # results to the bit those of Engine.run); engine_seconds: the group's time shared out
        t0 = time.perf_counter()
        group = eng.run_lanes(runs[g:g + LOCKSTEP])
        secs[g:g + len(group)] = (time.perf_counter() - t0) / len(group)
        for r, run in enumerate(group, start=g):
            if isinstance(run, SimulationError):
                div[r], failure[r] = True, str(run)
                maxe[r] = rms[r] = np.inf
                continue
            # per joint along rows of the transposed copies: 6x faster than reducing (K, n) over axis 0
            e, u = np.ascontiguousarray(run.error.T), np.ascontiguousarray(run.tau_motor.T)
            maxe[r] = np.maximum(e.max(axis=1), -e.min(axis=1))
            rms[r] = np.sqrt(np.einsum("ij,ij->i", e, e) / e.shape[1])
            margin[r] = 1.0 - np.maximum(u.max(axis=1), -u.min(axis=1)) / ctx.rated_torque
            sat[r] = int(np.count_nonzero(run.saturation))
    return {"maxe": maxe, "rms": rms, "margin": margin, "sat": sat, "diverged": div, "failure": failure,
            "seconds": secs}


# ----------------------------------------------------------------------------- the table
def table_columns(prep: Prepared, batch_samples: np.ndarray, res: dict) -> dict[str, list | np.ndarray]:
    """The part's columns: sample, the study's parameters, then the summary."""
    study, joints = prep.study, prep.model.joint_names
    cols: dict[str, list | np.ndarray] = {"sample": np.asarray(batch_samples, dtype=np.int64)}
    vals = parameter_values(study, batch_samples)
    for p in study.parameters:
        v = vals[p.name]
        cols[p.name] = [str(x) for x in v] if p.categorical else np.asarray(v, dtype=float)
    maxe = res["maxe"]
    cols["max_error"] = np.max(maxe, axis=1)
    for k, j in enumerate(joints):
        cols[f"max_error.{j}"] = maxe[:, k]
    for k, j in enumerate(joints):
        cols[f"rms_error.{j}"] = res["rms"][:, k]
    for k, j in enumerate(joints):
        cols[f"torque_margin.{j}"] = res["margin"][:, k]
    cols["saturated_periods"] = res["sat"]
    cols["diverged"] = res["diverged"]
    cols["failure"] = list(res["failure"])
    cols["engine_seconds"] = res["seconds"]
    return cols


def _have_arrow() -> bool:
    try:
        import pyarrow  # noqa: F401
        import pyarrow.parquet  # noqa: F401
    except ImportError:
        return False
    return True


class PartStore:
    """The part files of a sweep folder: Parquet, or CSV where pyarrow is missing."""

    def __init__(self, out: Path, fmt: str):
        self.out, self.fmt = Path(out), fmt
        self.dir = self.out / "parts"

    def path(self, index: int) -> Path:
        return self.dir / f"part-{index:06d}.{self.fmt}"

    def write(self, index: int, cols: dict) -> Path:
        import tempfile

        if self.dir.is_symlink():
            raise SweepError(f"{self.dir}: is a symbolic link; a sweep writes its parts only into its own folder")
        self.dir.mkdir(parents=True, exist_ok=True)
        final = self.path(index)
        fd, tmp = tempfile.mkstemp(prefix=f".{final.name}.", suffix=".tmp", dir=self.dir)
        os.close(fd)
        tmp = Path(tmp)
        try:
            if self.fmt == "parquet":
                import pyarrow as pa
                import pyarrow.parquet as pq

                pq.write_table(pa.table({k: (list(v) if isinstance(v, list) else v) for k, v in cols.items()}), tmp)
            else:
                tmp.write_text(_csv_text(cols))
            with open(tmp, "rb") as fh:
                os.fsync(fh.fileno())
            os.replace(tmp, final)                 # renames over the name: a link there is not followed
        except OSError as exc:
            tmp.unlink(missing_ok=True)
            raise SweepError(f"{final}: cannot write ({exc.strerror or exc})") from None
        except BaseException:
            tmp.unlink(missing_ok=True)
            raise
        return final

    def read(self, index: int) -> dict[str, np.ndarray] | None:
        """A part's columns, or None when it is missing or not whole."""
        p = self.path(index)
        if not p.is_file():
            return None
        try:
            if self.fmt == "parquet":
                import pyarrow.parquet as pq

                t = pq.read_table(p)
                return {c: t.column(c).to_numpy(zero_copy_only=False) for c in t.column_names}
            return _read_csv(p.read_text())
        except Exception:           # a torn or foreign file: computed again
            return None


def _csv_text(cols: dict) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    names = list(cols)
    w.writerow(names)
    n = len(cols["sample"])
    for i in range(n):
        row = []
        for k in names:
            v = cols[k][i]
            if isinstance(v, (bool, np.bool_)):
                row.append("true" if v else "false")
            elif isinstance(v, (float, np.floating)):
                row.append(repr(float(v)))
            else:
                row.append(str(v))
        w.writerow(row)
    return buf.getvalue()


def _read_csv(text: str) -> dict[str, np.ndarray]:
    rows = list(csv.reader(io.StringIO(text)))
    names, body = rows[0], rows[1:]
    out = {}
    for c, name in enumerate(names):
        col = [r[c] for r in body]
        if name in ("sample", "saturated_periods"):
            out[name] = np.array([int(x) for x in col], dtype=np.int64)
        elif name == "diverged":
            out[name] = np.array([x == "true" for x in col])
        else:
            try:
                out[name] = np.array([float(x) for x in col])
            except ValueError:
                out[name] = np.array(col, dtype=object)
    return out


def read_parts(out: Path) -> dict[str, np.ndarray]:
    """The samples of a sweep folder's whole parts so far (a sweep running or stopped), by column."""
    out = Path(out)
    try:
        meta = json.loads((out / "sweep.json").read_text())
        total, batch, fmt = int(meta["samples"]), int(meta["batch"]), str(meta["parts"])
    except (OSError, ValueError, KeyError, TypeError):
        raise SweepError(f"{out}: no readable sweep.json; not a folder written by `sdt-gen sweep`") from None
    from sdt_sym.model.study import MAX_SAMPLES

    if fmt not in ("parquet", "csv") or not 0 < batch <= MAX_SAMPLES or not 0 < total <= MAX_SAMPLES:
        raise SweepError(f"{out}/sweep.json: not a sweep record")
    store = PartStore(out, fmt)
    cols: dict[str, list] = {}
    for b, start in enumerate(range(0, total, batch)):
        part = store.read(b)
        if part is None or not np.array_equal(part.get("sample"), np.arange(start, min(start + batch, total))):
            continue
        for k, v in part.items():
            cols.setdefault(k, []).append(v)
    if not cols:
        raise SweepError(f"{out}: no part written yet")
    return {k: np.concatenate(v) for k, v in cols.items()}


def read_table(out: Path) -> dict[str, np.ndarray]:
    """A finished sweep folder's table (results.parquet or results.csv), by column."""
    out = Path(out)
    if (out / "results.parquet").is_file() and _have_arrow():
        import pyarrow.parquet as pq

        t = pq.read_table(out / "results.parquet")
        return {c: t.column(c).to_numpy(zero_copy_only=False) for c in t.column_names}
    if (out / "results.csv").is_file():
        return _read_csv((out / "results.csv").read_text())
    raise SweepError(f"{out}: no results.parquet or results.csv; run `sdt-gen sweep STUDY --out {out}` to finish it")


# ----------------------------------------------------------------------------- the folder
def _check_folder(out: Path, study: Study, fmt: str) -> bool:
    """Whether ``out`` already holds this study's run (True), is free for it (False), or
    belongs to something else (:class:`SweepError`); reads only."""
    meta = out / "sweep.json"
    if out.exists() and not out.is_dir():
        raise SweepError(f"{out}: exists and is not a folder")
    for name in OWN_NAMES:
        p = out / name
        if p.is_symlink() or (name != "parts" and os.path.lexists(p) and not p.is_file()) or (
                name == "parts" and os.path.lexists(p) and not p.is_dir()):
            raise SweepError(f"{p}: is a symbolic link or not a regular "
                             f"{'folder' if name == 'parts' else 'file'}; a sweep writes nothing through a link "
                             "(move it away)")
    if meta.is_file():
        try:
            doc = json.loads(meta.read_text())
        except (OSError, ValueError):
            raise SweepError(f"{out}/sweep.json: not a sweep record; give another --out") from None
        want = {"format": FORMAT, "study_sha256": study.sha256, "samples": study.total, "batch": study.batch,
                "parts": fmt}
        got = {k: doc.get(k) if isinstance(doc, dict) else None for k in want}
        if got != want:
            what = ", ".join(k for k in want if got[k] != want[k])
            raise SweepError(f"{out}: holds a sweep of another study or setup ({what} differ"
                             + (f", from {doc.get('study')}" if isinstance(doc, dict) and doc.get("study") else "")
                             + "); give another --out")
        return True
    if out.is_dir() and any(out.iterdir()):
        raise SweepError(f"{out}: exists, is not empty and holds no sweep; give a new or empty folder")
    return False


def _claim_folder(out: Path, study: Study, fmt: str) -> None:
    from sdt_sym.files import atomic_write

    atomic_write(out / "study.toml", study.text, follow_links=False)
    atomic_write(out / "sweep.json", follow_links=False, data=json.dumps({"format": FORMAT, "study": study.source,
                                                 "study_sha256": study.sha256, "samples": study.total,
                                                 "batch": study.batch, "parts": fmt}, indent=2) + "\n")


def _finish(out: Path, store: PartStore, n_batches: int, write_csv: bool) -> Path:
    cols: dict[str, list] = {}
    for b in range(n_batches):
        part = store.read(b)
        for k, v in part.items():
            cols.setdefault(k, []).append(v)
    table = {k: np.concatenate(v) for k, v in cols.items()}
    from sdt_sym.files import atomic_write

    written = None
    if store.fmt == "parquet":
        import pyarrow as pa
        import pyarrow.parquet as pq

        buf = pa.BufferOutputStream()
        pq.write_table(pa.table({k: (v.tolist() if v.dtype == object else v) for k, v in table.items()}), buf)
        written = atomic_write(out / "results.parquet", buf.getvalue().to_pybytes(), follow_links=False)
    if write_csv or store.fmt == "csv":
        written = atomic_write(out / "results.csv", _csv_text(table), follow_links=False)
    return written


class _Progress:
    """A one-line progress bar on a terminal; a line per tenth elsewhere; nothing with -q."""

    def __init__(self, total: int, done: int, quiet: bool, stream=None):
        self.stream = stream or sys.stderr
        self.total, self.done, self.start_done = total, done, done
        self.quiet = quiet
        self.tty = hasattr(self.stream, "isatty") and self.stream.isatty()
        self.t0 = time.perf_counter()
        self.next_line = done + max(1, total // 10)

    def add(self, k: int) -> None:
        self.done += k
        if self.quiet:
            return
        dt = time.perf_counter() - self.t0
        rate = (self.done - self.start_done) / dt if dt > 0 else 0.0
        eta = (self.total - self.done) / rate if rate > 0 else math.inf
        frac = self.done / self.total
        text = (f"{self.done}/{self.total} samples ({100 * frac:.0f} %), {rate:.1f}/s, "
                f"{'ETA ' + _hms(eta) if math.isfinite(eta) else ''}")
        if self.tty:
            bar = "#" * int(30 * frac)
            self.stream.write(f"\rsweep: [{bar:30s}] {text}   ")
            self.stream.flush()
        elif self.done >= self.next_line or self.done == self.total:
            self.stream.write(f"sdt-gen: {text}\n")
            self.stream.flush()
            self.next_line = self.done + max(1, self.total // 10)

    def close(self) -> None:
        if self.tty and not self.quiet:
            self.stream.write("\n")
            self.stream.flush()


def _hms(s: float) -> str:
    s = int(round(s))
    return f"{s // 3600}h{s // 60 % 60:02d}m" if s >= 3600 else f"{s // 60}m{s % 60:02d}s"


@dataclass
class SweepSummary:
    out: Path
    table: Path | None
    total: int
    computed: int
    seconds: float
    workers: int
    engine_seconds: float
    startup: float = 0.0             # of ``seconds``: starting or reaching the cluster, shipping the context

    @property
    def rate(self) -> float:
        return self.computed / self.seconds if self.seconds > 0 else math.nan


def dask_available() -> bool:
    try:
        import distributed  # noqa: F401
    except ImportError:
        return False
    return True


def run_sweep(study: Study, out: Path, workers: int | None = None, scheduler: str | None = None,
              serial: bool = False, write_csv: bool = False, quiet: bool = False, log=lambda msg: None,
              stop_after: int | None = None) -> SweepSummary:
    """Run the study's missing samples into ``out``; see the module's doc.

    ``workers``: local worker processes (default: every core); ``scheduler``: the
    address of a running Dask scheduler instead; ``serial``: in this process.
    ``stop_after``: stop after that many parts are written (for tests of resuming).
    """
    out = Path(out)
    fmt = "parquet" if _have_arrow() else "csv"
    if fmt == "csv":
        log("pyarrow is not installed: the parts and the table are CSV (pip install 'sdt-sym[sweep]' for Parquet)")
    if not serial and not dask_available():
        if scheduler:
            raise SweepError("--scheduler needs Dask (pip install 'sdt-sym[sweep]')")
        log("Dask is not installed: running the samples serially in this process "
            "(pip install 'sdt-sym[sweep]' for all cores)")
        serial = True
    if scheduler and not serial:
        _check_scheduler(scheduler)       # before anything is built or written
    ours = _check_folder(out, study, fmt)
    store = PartStore(out, fmt)
    ranges = batches_of(study)
    todo = [b for b, r in enumerate(ranges) if not (ours and _part_whole(store, b, r))]
    done = study.total - sum(len(ranges[b]) for b in todo)
    prep = None
    if todo:
        prep = prepare(study, log)        # loads, tunes and builds before anything is written
        if not ours:
            _claim_folder(out, study, fmt)
    if done:
        log(f"{out}: {len(ranges) - len(todo)} of {len(ranges)} parts already written ({done} samples); "
            f"computing the other {study.total - done}")
    bar = _Progress(study.total, done, quiet)
    t0 = time.perf_counter()
    engine_seconds = 0.0
    written = computed = 0
    nworkers, startup = 1, 0.0

    def write(b: int, res: dict) -> None:
        nonlocal engine_seconds, written, computed
        store.write(b, table_columns(prep, np.arange(ranges[b].start, ranges[b].stop), res))
        engine_seconds += float(np.sum(res["seconds"]))
        written += 1
        computed += len(ranges[b])
        bar.add(len(ranges[b]))

    try:
        if serial or not todo:
            for b in todo:
                if stop_after is not None and written >= stop_after:
                    break
                write(b, run_batch(prep.context, make_batch(prep, b, ranges[b])))
        else:
            nworkers, startup = _run_dask(prep, ranges, todo, write, workers, scheduler, log,
                                          lambda: stop_after is not None and written >= stop_after)
    finally:
        bar.close()
    seconds = time.perf_counter() - t0
    table = None
    if all(_part_whole(store, b, r) for b, r in enumerate(ranges)):
        table = out / ("results.parquet" if fmt == "parquet" else "results.csv")
        if todo or not table.is_file() or (write_csv and not (out / "results.csv").is_file()):
            table = _finish(out, store, len(ranges), write_csv)
    return SweepSummary(out, table, study.total, computed, seconds, nworkers, engine_seconds, startup)


def _part_whole(store: PartStore, b: int, r: range) -> bool:
    part = store.read(b)
    return part is not None and "sample" in part and np.array_equal(part["sample"], np.arange(r.start, r.stop))


def _check_scheduler(address: str) -> None:
    """A reachable ``tcp://HOST:PORT`` (or ``HOST:PORT``), else :class:`SweepError`."""
    import re
    import socket

    m = re.fullmatch(r"(?:tcp://)?(\[[0-9a-fA-F:]+\]|[A-Za-z0-9.-]+):([0-9]{1,5})", address)
    if not m or not 0 < int(m.group(2)) < 65536:
        raise SweepError(f"--scheduler {address[:80]!r}: not an address of the form tcp://HOST:PORT")
    host = m.group(1).strip("[]")
    try:
        socket.create_connection((host, int(m.group(2))), timeout=10).close()
    except OSError as exc:
        raise SweepError(f"cannot reach the Dask scheduler at {address}: {exc.strerror or exc}") from None


@contextmanager
def _workers_ignore_ctrl_c():
    """SIGINT ignored while the local workers are spawned, so they inherit it ignored: Ctrl-C on a
    terminal signals the whole process group, and this process alone should answer it (shut the
    cluster down, keep the parts, one line), not every worker with a traceback of its own."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)


@contextmanager
def _quiet_on_ctrl_c():
    """Ctrl-C silences Dask's loggers before the interrupt unwinds: the local scheduler runs in
    this process and logs, with a traceback, every operation the interrupt cuts short (a
    scatter, a gather) while the cluster shuts down; the command's one line says what happened.
    The loggers' levels are restored when the cluster is gone."""
    import logging
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    roots = ("distributed", "tornado", "asyncio")
    silenced: dict[logging.Logger, int] = {}

    def interrupted(signum, frame):
        # every logger of theirs that exists now: Dask sets some children's levels itself
        names = set(roots) | {n for n in logging.root.manager.loggerDict if n.split(".")[0] in roots}
        for name in sorted(names):
            lg = logging.getLogger(name)
            silenced.setdefault(lg, lg.level)
            lg.setLevel(logging.CRITICAL + 1)
        signal.signal(signal.SIGINT, old)
        raise KeyboardInterrupt

    old = signal.signal(signal.SIGINT, interrupted)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)
        for lg, level in silenced.items():
            lg.setLevel(level)


def _run_dask(prep: Prepared, ranges, todo, write, workers, scheduler, log, stop) -> tuple[int, float]:
    """Run batches ``todo`` on Dask; the number of workers and the seconds to start."""
    with _quiet_on_ctrl_c():
        return _run_on_cluster(prep, ranges, todo, write, workers, scheduler, log, stop)


def _run_on_cluster(prep: Prepared, ranges, todo, write, workers, scheduler, log, stop) -> tuple[int, float]:
    import logging

    from distributed import Client, LocalCluster, as_completed, wait

    cluster = None
    t0 = time.perf_counter()
    if scheduler:
        try:
            client = Client(scheduler, timeout="10s")
        except (OSError, TimeoutError, ValueError) as exc:
            raise SweepError(f"cannot reach the Dask scheduler at {scheduler}: {exc}") from None
    else:
        import dask

        n = workers or os.cpu_count() or 1
        # Dask's workers start with MALLOC_TRIM_THRESHOLD_=65536, so glibc may hand the engine's
        # megabyte-sized result arrays back to the system after a sample and the next sample
        # fault them in again; a trim threshold above those arrays keeps them.
        with dask.config.set({"distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": 1 << 28}), \
                _workers_ignore_ctrl_c():
            cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, host="127.0.0.1",
                                   dashboard_address=None, scheduler_port=0, silence_logs=logging.ERROR)
        client = Client(cluster)
    try:
        nworkers = len(client.scheduler_info()["workers"]) or 1
        log(f"{'scheduler ' + scheduler if scheduler else 'local cluster'}: {nworkers} workers")
        ctx = client.scatter(prep.context, broadcast=True, hash=False)
        tag = prep.study.sha256[:10]
        # every worker imports the package and loads the libraries once, before the first batch
        warm = [client.submit(_warm, ctx, key=f"sdt-sweep-warm-{tag}-{i}", workers=[addr], allow_other_workers=True,
                              pure=False) for i, addr in enumerate(client.scheduler_info()["workers"])]
        wait(warm, timeout=300)
        startup = time.perf_counter() - t0
        pending = list(todo)
        window = max(2, 3 * nworkers)

        def submit(b):
            return client.submit(run_batch, ctx, make_batch(prep, b, ranges[b]), key=f"sdt-sweep-{tag}-{b}",
                                 retries=3, pure=False)

        futures = {}
        ac = as_completed()
        while pending and len(futures) < window:
            b = pending.pop(0)
            f = submit(b)
            futures[f.key] = b
            ac.add(f)
        for fut in ac:
            b = futures.pop(fut.key)
            try:
                res = fut.result()
            except Exception as exc:               # retried by Dask; still failing
                raise SweepError(f"samples {ranges[b].start}-{ranges[b].stop - 1} failed on the cluster: "
                                 f"{type(exc).__name__}: {' '.join(str(exc).split())[:300]}", build=True) from None
            write(b, res)
            fut.release()
            if stop():
                break
            if pending:
                nb = pending.pop(0)
                f = submit(nb)
                futures[f.key] = nb
                ac.add(f)
        return nworkers, startup
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
