"""sdt-gen output: freshness, byte-identity, the C API, the binding and its errors.

Every bundled model is generated into a temporary folder, compiled, and checked
against the symbolic model and against Pinocchio at seeded random states, one
sample at a time and in batch, to 1e-9 relative.
"""
from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from sdt_sym import load_dynamics, load_model
from sdt_sym.runtime import build
from sdt_sym.runtime.build import C_FLAGS, compile_c, compiler, dynamics_sources
from sdt_sym.codegen.emit import check_output, write_output
from references import christoffel_symbols, dh_link_transforms, pinocchio_mass_matrix, pinocchio_model
from helpers import MODELS, MODELS_BY_COST, SLOW_SYMBOLIC, assert_batch_close, assert_rel, needs_cc, numeric, rendered, states

REPO = Path(__file__).resolve().parents[2]
pin = pytest.importorskip("pinocchio")


def test_generated_sdt_is_fresh():
    """The committed generated/sdt is what sdt-gen produces now (the CI freshness check)."""
    result = check_output("sdt", REPO / "generated" / "sdt")
    assert result.fresh, "generated/sdt is stale; run `sdt-gen`\n" + result.diff[:4000]


def test_regeneration_is_byte_identical_across_processes(tmp_path):
    """Another process with another hash seed writes the same bytes."""
    first = rendered("sdt")
    env = dict(os.environ, PYTHONHASHSEED="4242")
    subprocess.run([sys.executable, "-m", "sdt_sym", "--model", "sdt", "--out", str(tmp_path / "b"), "-q",
                    "--no-compile"], check=True, env=env, cwd=tmp_path)
    second = {p.name: p.read_bytes() for p in (tmp_path / "b").iterdir()}
    assert first == second


def test_headers_carry_provenance_and_nothing_machine_specific():
    files = rendered("sdt")
    manifest = json.loads(files["manifest.json"])
    assert manifest["model_sha256"] == load_model("sdt").sha256
    assert {"sympy", "casadi", "generator"} <= set(manifest)
    for fn, data in files.items():
        text = data.decode()
        if fn.endswith((".c", ".h", ".md")):
            assert "Do not edit" in text.split("\n", 2)[0] + text.split("\n", 2)[1], fn
            assert load_model("sdt").sha256[:16] in text[:400], fn
        assert str(REPO) not in text and os.uname().nodename not in text, fn
        assert not re.search(r"20\d\d-\d\d-\d\d", text), fn


@needs_cc
def test_c_is_strict_c99_reentrant_and_heap_free(generated, tmp_path):
    for name in ("sdt", "planar_2r"):
        out = generated(name)
        for src in (f"{name}_dynamics.c", f"{name}_casadi.c", f"{name}_casadi_cold.c"):
            text = (out / src).read_text()
            assert not re.search(r"\b(malloc|calloc|realloc|free)\s*\(", text), src
            for line in text.splitlines():      # file-scope statics must be const data or functions
                if line.startswith("static ") and "(" not in line:
                    assert line.startswith("static const "), line
            compile_c([out / src], tmp_path / f"{src}.so", flags=C_FLAGS + [f"-I{out}"], shared=True)


HARNESS = r"""
#include <stdio.h>
#include "{name}_dynamics.h"
#define N {NAME}_DOF
int main(void) {
  double q[N], qd[N], qdd[N], tau[N], M[N * N], g[N], h[N], qddf[N], tl[N], je[N], C[N * N * N];
  double bq[3 * N], bt[3 * N];
  int i, s, rc = 0;
  while (1) {
    for (i = 0; i < N; ++i) if (scanf("%lf", &q[i]) != 1) return rc;
    for (i = 0; i < N; ++i) if (scanf("%lf", &qd[i]) != 1) return 10;
    for (i = 0; i < N; ++i) if (scanf("%lf", &qdd[i]) != 1) return 10;
    rc |= {name}_inverse_dynamics(q, qd, qdd, tau);
    rc |= {name}_mass_matrix(q, M);
    rc |= {name}_gravity_torques(q, g);
    rc |= {name}_velocity_terms(q, qd, h);
    rc |= {name}_forward_dynamics(q, qd, tau, qddf);
    rc |= {name}_load_torque(q, qd, qdd, tl);
    rc |= {name}_effective_inertia(q, je);
    rc |= {name}_coriolis_coefficients(q, C);
    for (s = 0; s < 3; ++s) for (i = 0; i < N; ++i) bq[s * N + i] = q[i] + s;
    rc |= {name}_gravity_torques_batch(3, bq, bt);
    for (i = 0; i < N; ++i) printf("%.17g ", tau[i]);
    for (i = 0; i < N * N; ++i) printf("%.17g ", M[i]);
    for (i = 0; i < N; ++i) printf("%.17g ", g[i]);
    for (i = 0; i < N; ++i) printf("%.17g ", h[i]);
    for (i = 0; i < N; ++i) printf("%.17g ", qddf[i]);
    for (i = 0; i < N; ++i) printf("%.17g ", tl[i]);
    for (i = 0; i < N; ++i) printf("%.17g ", je[i]);
    for (i = 0; i < N * N * N; ++i) printf("%.17g ", C[i]);
    for (i = 0; i < 3 * N; ++i) printf("%.17g ", bt[i]);
    printf("\n");
  }
}
"""


@pytest.mark.slow
@needs_cc
@pytest.mark.parametrize("name", ["sdt", "puma560"])
def test_c_api_under_address_and_undefined_sanitizers(name, generated, tmp_path):
    out = generated(name)
    n = load_model(name).n
    (tmp_path / "harness.c").write_text(HARNESS.replace("{name}", name).replace("{NAME}", name.upper()))
    exe = compile_c([tmp_path / "harness.c", *dynamics_sources(out, name)],
                    tmp_path / "harness", flags=C_FLAGS + ["-g", "-O1", "-fsanitize=address,undefined",
                                                            "-fno-sanitize-recover=all", f"-I{out}"])
    q, qd, qdd = states(n, 20, seed=99)
    stdin = "\n".join(" ".join(f"{x:.17g}" for x in np.concatenate(s)) for s in zip(q, qd, qdd)) + "\n"
    proc = subprocess.run([str(exe)], input=stdin, capture_output=True, text=True,
                          env=dict(os.environ, ASAN_OPTIONS="detect_leaks=1:abort_on_error=1"))
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "runtime error" not in proc.stderr and "AddressSanitizer" not in proc.stderr, proc.stderr[-2000:]
    rows = [np.array(line.split(), dtype=float) for line in proc.stdout.strip().splitlines()]
    assert len(rows) == 20
    dyn = load_dynamics(out)
    for row, a, b, c in zip(rows, q, qd, qdd):
        parts = np.split(row, np.cumsum([n, n * n, n, n, n, n, n, n ** 3]))
        tau = dyn.inverse_dynamics(a, b, c)
        assert_rel(parts[0], tau, rel=1e-15, what="tau")
        assert_rel(parts[1], dyn.mass_matrix(a).ravel(), rel=1e-15, what="M")
        assert_rel(parts[4], c, rel=1e-9, what="forward(inverse(qdd))")
        assert_rel(parts[7], dyn.coriolis_coefficients(a).ravel(), rel=1e-15, what="h")
        assert_rel(parts[8], dyn.gravity_torques(np.array([a + s for s in range(3)])).ravel(), rel=1e-15)


def pin_point(pm, model, name, q, qd, qdd):
    """Position, velocity and classical acceleration of a model point from Pinocchio."""
    pt = next(p for p in model.points if p.name == name)
    k = model.joint_index(pt.link)
    post = dh_link_transforms(model)[k][1]
    X = pin.SE3(post[:3, :3], post[:3, :3] @ np.array(pt.position) + post[:3, 3])
    fid = pm.addFrame(pin.Frame(name, k + 1, X, pin.FrameType.OP_FRAME)) if not pm.existFrame(name) \
        else pm.getFrameId(name)
    data = pm.createData()
    pin.forwardKinematics(pm, data, q, qd, qdd)
    pin.updateFramePlacements(pm, data)
    ref = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
    return (data.oMf[fid].translation, pin.getFrameVelocity(pm, data, fid, ref).linear,
            pin.getFrameClassicalAcceleration(pm, data, fid, ref).linear)


def compare_compiled(name, generated, symbolic: bool):
    """The compiled functions of a bundled model against Pinocchio (and the Christoffel
    symbols of its mass matrix) at 200 seeded states, and, with ``symbolic``, against the
    exact closed forms too."""
    m = load_model(name)
    dyn = load_dynamics(generated(name))
    assert dyn.backend == "c"
    f = numeric(name) if symbolic else None
    pm = pinocchio_model(m)
    data = pm.createData()
    n = m.n
    Q, QD, QDD = states(n, 200, seed=2026)
    batch = {"tau": dyn.inverse_dynamics(Q, QD, QDD), "M": dyn.mass_matrix(Q), "g": dyn.gravity_torques(Q),
             "h": dyn.coriolis_coefficients(Q), "vel": dyn.velocity_terms(Q, QD),
             "tl": dyn.load_torque(Q, QD, QDD), "jeff": dyn.effective_inertia(Q)}
    assert batch["M"].shape == (200, n, n) and batch["h"].shape == (200, n, n, n)
    r = np.array([j.actuator.gear_ratio for j in m.joints])
    jm = np.array([j.actuator.rotor_inertia for j in m.joints])
    for s, (q, qd, qdd) in enumerate(zip(Q, QD, QDD)):
        tau = pin.rnea(pm, data, q, qd, qdd)
        M = pin.crba(pm, data, q)
        M = np.triu(M) + np.triu(M, 1).T
        g = pin.computeGeneralizedGravity(pm, data, q)
        single = dyn.inverse_dynamics(q, qd, qdd)
        assert single.shape == (n,)
        assert_batch_close(single, batch["tau"][s], batch["tau"], "tau one sample vs batch")
        assert_rel(single, tau, what="tau vs pinocchio")
        if symbolic:
            assert_rel(single, np.ravel(f["tau"](q, qd, qdd)), what="tau vs symbolic")
        assert_rel(dyn.mass_matrix(q), M, what="M")
        assert_rel(batch["M"][s], M, what="M batch")
        assert_rel(batch["g"][s], g, what="g", floor=np.max(np.abs(tau)))
        assert_rel(batch["vel"][s], pin.rnea(pm, data, q, qd, np.zeros(n)) - g, what="velocity terms",
                   floor=np.max(np.abs(tau)))
        if symbolic:
            assert_rel(batch["h"][s], np.reshape(f["h"](q), (n, n, n)), what="h vs symbolic")
        if s < 50:
            assert_rel(batch["h"][s], christoffel_symbols(lambda x: pinocchio_mass_matrix(pm, data, x), q), rel=1e-7,
                       floor=np.max(np.abs(M)), what="h vs Christoffel symbols of Pinocchio's D")
        assert_rel(dyn.forward_dynamics(q, qd, tau), pin.aba(pm, data, q, qd, tau), rel=1e-8, what="aba")
        Md, bias = dyn.drive_terms(q, qd)
        assert_rel(Md, M, what="drive terms M")
        assert_rel(bias, pin.nonLinearEffects(pm, data, q, qd), what="drive terms tau_v + g", floor=np.max(np.abs(tau)))
        # eqs. (3), (4) from Pinocchio's numbers
        assert_rel(batch["tl"][s], (tau - np.diag(M) * qdd) / r, what="load torque", floor=np.max(np.abs(tau)))
        assert_rel(batch["jeff"][s], jm + np.diag(M) / r**2, what="effective inertia")
    for p in m.points:
        pos, vel, acc = dyn.point(p.name, Q[:20], QD[:20], QDD[:20])
        for s in range(20):
            ref = pin_point(pm, m, p.name, Q[s], QD[s], QDD[s])
            for got, want, what in zip((pos[s], vel[s], acc[s]), ref, ("pos", "vel", "acc")):
                assert_rel(got, want, floor=1.0, what=f"{p.name} {what}")


@needs_cc
@pytest.mark.parametrize("name", MODELS_BY_COST)
def test_compiled_functions_against_symbolic_and_pinocchio_ref(name, generated):
    # the exact closed forms of the slow-to-expand models: in the slow test below
    compare_compiled(name, generated, symbolic=name not in SLOW_SYMBOLIC)


@needs_cc
@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(SLOW_SYMBOLIC))
def test_compiled_functions_against_expanded_closed_forms_ref(name, generated):
    compare_compiled(name, generated, symbolic=True)


@needs_cc
def test_binding_rejects_bad_shapes_and_non_finite_inputs(generated):
    dyn = load_dynamics(generated("sdt"))
    q = np.zeros(4)
    with pytest.raises(ValueError, match=r"sdt.inverse_dynamics: q must have shape \(4,\) or \(N, 4\), got \(3,\)"):
        dyn.inverse_dynamics(q[:3], q, q)
    with pytest.raises(ValueError, match=r"qd\[2\] is not finite \(nan\)"):
        dyn.inverse_dynamics(q, np.array([0, 0, np.nan, 0]), q)
    with pytest.raises(ValueError, match=r"q\[1, 3\] is not finite \(inf\)"):
        Q = np.zeros((3, 4))
        Q[1, 3] = np.inf
        dyn.mass_matrix(Q)
    with pytest.raises(ValueError, match="qd has 2 samples, q has 3"):
        dyn.velocity_terms(np.zeros((3, 4)), np.zeros((2, 4)))
    with pytest.raises(TypeError, match="takes 3 arguments"):
        dyn.inverse_dynamics(q, q)
    # lists, integers and non-contiguous arrays are converted, not rejected
    wide = np.zeros((4, 8))[:, ::2]
    np.testing.assert_array_equal(dyn.inverse_dynamics([0, 0, 0, 0], q, q), dyn.inverse_dynamics(q, q, q))
    np.testing.assert_array_equal(dyn.mass_matrix(wide), dyn.mass_matrix(np.zeros((4, 4))))


@needs_cc
def test_casadi_fallback_without_a_compiler(generated, monkeypatch):
    out = generated("sdt")
    c = load_dynamics(out)
    monkeypatch.setattr("sdt_sym.runtime.loader.compiler", lambda: None)
    with pytest.warns(UserWarning, match="no C compiler found"):
        f = load_dynamics(out)
    assert f.backend == "casadi"
    Q, QD, QDD = states(4, 7)
    np.testing.assert_allclose(f.inverse_dynamics(Q, QD, QDD), c.inverse_dynamics(Q, QD, QDD), rtol=1e-13)
    np.testing.assert_allclose(f.coriolis_coefficients(Q[0]), c.coriolis_coefficients(Q[0]), rtol=1e-13)
    pos, vel, acc = f.point("pilot_head", Q, QD, QDD)
    np.testing.assert_allclose(acc, c.point("pilot_head", Q, QD, QDD)[2], rtol=1e-12, atol=1e-12)
    with pytest.raises(ValueError, match=r"qd\[0, 1\] is not finite"):
        QD[0, 1] = np.nan
        f.inverse_dynamics(Q, QD, QDD)


def test_loader_refuses_edited_generated_code(tmp_path):
    out = tmp_path / "sdt"
    write_output(rendered("sdt"), out)
    with open(out / "sdt_dynamics.c", "a") as fh:
        fh.write("/* edited */\n")
    from sdt_sym.runtime.loader import GeneratedCodeError

    with pytest.raises(GeneratedCodeError, match="changed since generation"):
        load_dynamics(out)


def test_build_cache_is_keyed_by_content(generated, tmp_path, monkeypatch):
    if compiler() is None:
        pytest.skip("no C compiler")
    monkeypatch.setenv("SDT_SYM_CACHE", str(tmp_path / "cache"))
    out = generated("planar_2r")
    a = build.build_extension(out, "planar_2r")
    b = build.build_extension(out, "planar_2r")
    assert a == b and a.is_file()


def test_simulate_binding_parses_each_argument_into_a_c_variable_of_its_format_letters_type():
    """The extension's ``simulate`` takes its keywords, format letters and addresses from one table
    (``emit.SIMULATE_ARGS``); each address is declared, in the rendered binding or in the generated
    ``<name>_sim_options`` struct, with the C type its letter writes (CPython's "Parsing arguments":
    O PyObject *, i and p int, d double, n Py_ssize_t); the keyword list and the format follow the table."""
    import re

    from sdt_sym.codegen.emit import SIMULATE_ARGS, render

    files = {k: v.decode() for k, v in render("planar_2r").items()}
    ext = files["planar_2r_pyext.c"]
    body = ext[ext.index("static int Sim_call_parse("):]          # simulate's (and simulate_lanes') parser
    body = body[:body.index("\n}\n")]
    struct = files["planar_2r_sim.h"]
    end = struct.index("} planar_2r_sim_options;")
    struct = struct[struct.rindex("typedef struct", 0, end):end]
    ctype = {"O": "PyObject", "i": "int", "p": "int", "d": "double", "n": "Py_ssize_t"}

    def declared(name: str, text: str) -> str | None:
        """The type of ``name`` in a C declaration list of ``text`` (``int a, b = 0, *c;``)."""
        for m in re.finditer(r"^\s*(PyObject|int|double|Py_ssize_t)\s+([^;(]*);", text, re.M):
            names = [re.sub(r"\s*=.*", "", part).strip().lstrip("*").split("[")[0] for part in m.group(2).split(",")]
            if name in names:
                return m.group(1)
        return None

    for kw, letter, field in SIMULATE_ARGS:
        if field.startswith("opt."):
            got = declared(field[4:], struct)
        else:
            got = declared(field.split("[")[0], body)
        assert got == ctype[letter], (kw, letter, field, got)
    fmt = re.search(r'"([A-Za-z|]+):simulate"', body).group(1)
    assert fmt.replace("|", "") == "".join(letter for _, letter, _ in SIMULATE_ARGS)
    names = re.search(r"static char \*names\[\] = \{(.*?)NULL\};", body, re.S).group(1)
    assert re.findall(r'"(\w+)"', names) == [kw for kw, _, _ in SIMULATE_ARGS]
