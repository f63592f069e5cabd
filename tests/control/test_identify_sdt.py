"""The SDT identified from its own simulated closed loop (``tests/sdt_identification.py``; the same
pipeline as ``benchmarks/identification.py``): a hidden truth as the plant, the design's generated
controller with encoder quantisation, 1 % torque noise, ``sdt-gen excite``'s motion; slow (the
excitation's optimisation and three generated models)."""
from __future__ import annotations

import numpy as np
import pytest

import references
import sdt_identification as proof
from sdt_sym.cli import main
from sdt_sym.control.closedloop import run_scenario
from sdt_sym.control.generated import dynamics_for
from sdt_sym.control.identify import consistency_problems, log_csv
from sdt_sym.model.motion import load_motion, sample
from sdt_sym.model.robot import load_model, resolve_model_path

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def result():
    return proof.run_proof(seed=3)


def test_base_parameters_recovered_within_their_standard_deviations(result):
    z = (result.ident.wls - result.beta_true) / result.ident.wls_std
    assert np.all(np.abs(z) < 4.0), dict(zip(result.ident.base.names, z.round(2)))
    assert 0.4 < np.sqrt(np.mean(z ** 2)) < 1.8          # the stated standard deviations are the spread


def test_held_out_prediction_within_1_2_of_the_injected_noise(result):
    """Both as the fit sees them: through its zero-phase filter and decimation, on the held-out rows."""
    for key in ("wls", "physical"):
        assert np.all(result.ident.holdout_rms[key] <= 1.2 * result.filtered_noise_rms), (
            key, result.ident.holdout_rms[key], result.filtered_noise_rms)


def _jeff_pinocchio(model, q):
    """J_eff = J_m + d_kk / r^2 along q from Pinocchio's CRBA (independent of the generated code)."""
    import pinocchio as pin

    pm = references.pinocchio_model(model)
    data = pm.createData()
    r = np.array([j.actuator.gear_ratio for j in model.joints])
    jm = np.array([j.actuator.rotor_inertia for j in model.joints])
    d = np.array([np.diag(pin.crba(pm, data, x)) for x in q])
    return jm + d / r ** 2


def test_identified_model_is_consistent_and_gives_the_truths_table1(result):
    ident = result.ident.identified_model()
    assert consistency_problems(ident) == []
    typical = sample(load_motion("typical", ident.joint_names), ident.joint_names)
    q = typical.q[::50]
    j_id, j_true = _jeff_pinocchio(ident, q).max(axis=0), _jeff_pinocchio(result.truth, q).max(axis=0)
    assert np.allclose(j_id, j_true, rtol=0.01), (j_id, j_true)
    # and the generated code of the identified model gives the same J_eff,max
    dyn = dynamics_for(ident)
    assert np.allclose(np.asarray(dyn.effective_inertia(q)).max(axis=0), j_id, rtol=1e-9)


def test_ctc_on_the_identified_model_tracks_the_truth_better_than_the_design(result):
    """The nonlinear plant is the truth's chain; the controller the identified model's or the design's."""
    model, truth = result.model, result.truth
    ident = result.ident.identified_model()
    program = load_motion("typical", model.joint_names)
    dyn_truth = dynamics_for(truth)
    on_ident = run_scenario(ident, dynamics_for(ident), program, "nominal", plant="nonlinear", plant_model=dyn_truth)
    on_design = run_scenario(model, dynamics_for(model), program, "nominal", plant="nonlinear",
                             plant_model=dyn_truth)
    e_id = on_ident.runs["ctc_full"].max_abs_error
    e_design = on_design.runs["ctc_full"].max_abs_error
    assert np.all(e_id < 0.5 * e_design), (e_id, e_design)
    assert all(c.settled for c in on_ident.checks.values())


def test_the_command_line_identifies_from_the_log_file(result, tmp_path, capsys):
    data = tmp_path / "sdt_log.csv"
    data.write_text(log_csv(result.log, result.model))
    src = tmp_path / "sdt.toml"
    src.write_bytes(resolve_model_path("sdt")[0].read_bytes())
    out = tmp_path / "sdt_identified.toml"
    assert main(["identify", "--model", str(src), "--data", str(data), "--out", str(out), "-q"]) == 0
    assert "b1_m_planetary" in capsys.readouterr().out
    written = load_model(str(out))
    ident = result.ident.identified_model()
    for a, b in zip(written.joints, ident.joints):
        assert a.link.mass == pytest.approx(b.link.mass, rel=1e-6)
    # the comments of the bundled file are all kept
    keep = [x for x in src.read_text().splitlines() if x.lstrip().startswith("#")]
    assert keep == [x for x in out.read_text().splitlines() if x.lstrip().startswith("#")]
