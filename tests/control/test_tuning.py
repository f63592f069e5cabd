"""Table 1: effective inertias along the typical motion, PD gains, the closed-loop check."""
from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from sdt_sym import load_dynamics, load_model
from references import pinocchio_model
from sdt_sym.model.motion import load_motion, sample
from sdt_sym.control.tuning import closed_loop_check, gains, tune, worst_case_inertia
from sdt_sym.paper.data import OMEGA_R, TABLE1 as PAPER_TABLE1       # the paper's Section 4 and Table 1


def printed(x: float, digits: int) -> float:
    """x rounded (half up) to the significant digits the paper prints."""
    from decimal import ROUND_HALF_UP, Decimal

    d = Decimal(repr(x))
    return float(d.quantize(Decimal(1).scaleb(d.adjusted() - digits + 1), rounding=ROUND_HALF_UP))


# (joint, gain, significant digits printed in Table 1)
DIGITS = [(1, "kp", 3), (1, "kd", 4), (2, "kp", 3), (2, "kd", 3), (3, "kp", 3), (3, "kd", 2), (4, "kp", 3),
          (4, "kd", 3)]


@pytest.mark.parametrize("k, gain, digits", DIGITS)
def test_table1_gains_from_the_papers_jeff_max(k, gain, digits):
    """K_P (8) and K_D (7) from Table 1's own J_eff,max column, to the printed digits.

    Two entries do not follow from the printed J_eff,max: joint 1's gains follow
    from J_eff,1max = K_D / omega_r = 3.628 (K_D = J omega_r exactly under (7), (8)),
    which the table prints as 3.62; joint 2's K_D computes to 1.7849e5 and is printed
    1.79e5 (rounded twice).  Those are checked as such, not loosened.
    """
    row = PAPER_TABLE1[k - 1]
    jmax = row["jeff_max"]
    if k == 1:
        jmax = row["kd"] / OMEGA_R                       # the J_eff,1max the gains were computed from
        assert printed(jmax, 3) == pytest.approx(3.63) and math.floor(jmax * 100) / 100 == row["jeff_max"]
    kp, kd = gains(jmax, OMEGA_R)
    got = {"kp": kp, "kd": kd}[gain]
    if (k, gain) == (2, "kd"):
        assert printed(got, 3) == 1.78e5 and printed(printed(got, 4), 3) == row["kd"]
    else:
        assert printed(got, digits) == row[gain]


def test_closed_loop_check_with_python_control():
    jmax, jmin = 796.35, 700.0
    kp, kd = gains(jmax, OMEGA_R)
    at_max, at_min = closed_loop_check(kp, kd, jmax), closed_loop_check(kp, kd, jmin)
    assert at_max.zeta == pytest.approx(1.0, abs=1e-6) and at_max.omega_n == pytest.approx(OMEGA_R / 2)
    assert at_min.zeta > 1 and not at_min.oscillatory
    assert at_min.omega_n == pytest.approx(math.sqrt(kp / jmin))
    under = closed_loop_check(kp, kd / 2, jmax)                  # half the derivative gain: oscillates
    assert under.oscillatory and under.zeta == pytest.approx(0.5)


@pytest.fixture(scope="module")
def sdt_typical():
    m = load_model("sdt")
    dyn = load_dynamics("sdt")
    traj = sample(load_motion("typical", m.joint_names), m.joint_names)
    return m, dyn, traj


def test_jeff_along_the_motion_against_pinocchio_ref(sdt_typical):
    pin = pytest.importorskip("pinocchio")
    m, dyn, traj = sdt_typical
    pm = pinocchio_model(m)
    data = pm.createData()
    r = np.array([j.actuator.gear_ratio for j in m.joints])
    jm = np.array([j.actuator.rotor_inertia for j in m.joints])
    J = dyn.effective_inertia(traj.q)
    for i in range(0, len(traj.t), 500):
        M = pin.crba(pm, data, traj.q[i])
        np.testing.assert_allclose(J[i], jm + np.diag(M) / r**2, rtol=1e-12)


def test_sdt_matches_table1_jeff_max_within_one_percent(sdt_typical):
    m, dyn, traj = sdt_typical
    rows = tune(dyn.effective_inertia(traj.q), traj.t, m.joint_names, m.lowest_natural_frequency)
    for row, paper in zip(rows, PAPER_TABLE1):
        assert abs(row.jeff_max / paper["jeff_max"] - 1) < 0.01, row
    assert rows[3].variation == pytest.approx(0.0, abs=1e-12)        # d_44 is constant in a rigid chain
    for row in rows:
        assert row.zeta_min >= 1 - 1e-9
        assert row.omega_n_at_jmax == pytest.approx(m.lowest_natural_frequency / 2)
    everywhere = tune(dyn.effective_inertia(traj.q), traj.t, m.joint_names, m.lowest_natural_frequency,
                      rule="everywhere")
    for row in everywhere:
        assert row.omega_n_max <= m.lowest_natural_frequency / 2 * (1 + 1e-12) and row.zeta_min >= 1 - 1e-9


def test_calibration_is_reproducible_and_plausible():
    from sdt_sym.paper.calibrate import calibrate

    m = load_model("sdt")
    cal = calibrate(m)
    for j in m.joints:
        p = cal.params[j.name]
        assert (p["mass"], p["xx"], p["yy"], p["zz"]) == (j.link.mass, j.link.inertia[0][0], j.link.inertia[1][1],
                                                           j.link.inertia[2][2]), j.name
    masses = [j.link.mass for j in m.joints]
    assert 2000 < masses[0] < 5000 and all(200 < x < 1000 for x in masses[1:])


def test_worst_case_over_the_joint_range_bounds_the_motion(sdt_typical):
    m, dyn, traj = sdt_typical
    J = dyn.effective_inertia(traj.q)
    whole = worst_case_inertia(dyn, [j.q_limits for j in m.joints], samples=20000)
    assert len(whole) == m.n
    for k, (jmax, jmin, qmax, qmin) in enumerate(whole):
        assert jmax >= J[:, k].max() * (1 - 1e-12) and jmin <= J[:, k].min() * (1 + 1e-12)
        assert dyn.effective_inertia(qmax)[k] == pytest.approx(jmax)
        assert dyn.effective_inertia(qmin)[k] == pytest.approx(jmin)


@pytest.mark.slow
def test_cli_tune_json_and_trajectory_csv(tmp_path):
    tj = tmp_path / "t.json"
    run = subprocess.run([sys.executable, "-m", "sdt_sym", "tune", "--json", str(tj), "-q"], capture_output=True,
                         text=True)
    assert run.returncode == 0, run.stderr
    assert "[2704.8]" in run.stdout                                 # the paper's values side by side
    doc = json.loads(tj.read_text())
    assert doc["omega_r"] == 65.99 and [j["name"] for j in doc["joints"]] == ["planetary", "yaw", "roll", "pitch"]
    for j in doc["joints"]:
        assert {"name", "jeff_max", "jeff_min", "variation", "kp", "kd", "omega_n_max", "zeta_min"} <= set(j)
        assert 0 <= j["variation"] < 1 and j["kd"] == pytest.approx(2 * math.sqrt(j["kp"] * j["jeff_max"]))
        assert j["whole_range"]["jeff_max"] >= j["jeff_max"] * (1 - 1e-12)
    csv = tmp_path / "t.csv"
    run = subprocess.run([sys.executable, "-m", "sdt_sym", "trajectory", "--csv", str(csv), "--plot",
                          str(tmp_path / "f.png"), "--scenario", "vel_x20", "-q"], capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    header = csv.read_text().splitlines()[0].split(",")
    assert header[:2] == ["t_s", "q_planetary_rad"] and header[-1] == "qdd_pitch_rad_s2" and len(header) == 13
    data = np.loadtxt(csv, delimiter=",", skiprows=1)
    assert data[1, 0] == 0.001 and (tmp_path / "f.png").read_bytes()[:4] == b"\x89PNG"


def test_cli_broken_motion_exits_2(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "x"\n[[joint]]\nname = "yaw"\n[[joint.segment]]\ntarget = 1\nqd_max = -1\nqdd_max = 1\n')
    out = tmp_path / "keep.csv"
    out.write_text("old")
    run = subprocess.run([sys.executable, "-m", "sdt_sym", "trajectory", "--motion", str(bad), "--csv", str(out)],
                         capture_output=True, text=True)
    assert run.returncode == 2 and "Traceback" not in run.stderr
    assert run.stderr.strip() == f"{bad}: joint 'yaw' segment 1: qd_max must be > 0, not -1.0"
    assert out.read_text() == "old"


def test_tuning_result_is_what_was_computed_and_table1_stands_beside_it_for_the_paper_machine(sdt_typical):
    """tuning_result holds the computed tuning only; the paper layer adds Table 1's row to
    each joint of the paper's machine and nothing to a machine with other drives."""
    import dataclasses

    from sdt_sym.control.tuning import tuning_result
    from sdt_sym.paper.report import tune_header, with_table1

    m, dyn, traj = sdt_typical
    doc = tuning_result(m, traj, dyn, "paper", worst_case=False)
    rows = tune(dyn.effective_inertia(traj.q), traj.t, m.joint_names, m.lowest_natural_frequency)
    assert [(j["name"], j["kp"], j["kd"]) for j in doc["joints"]] == [(r.name, r.kp, r.kd) for r in rows]
    assert all("paper" not in j for j in doc["joints"])
    paper = with_table1(doc, m)
    for j, row in zip(paper["joints"], PAPER_TABLE1):
        assert j["paper"] == {**row, "variation": row["variation"] / 100}
    assert all("paper" not in j for j in doc["joints"])               # the computed document is not changed
    assert tune_header(m, traj, paper, "paper").startswith("Table 1 for sdt,")
    geared = dataclasses.replace(m, joints=tuple(dataclasses.replace(j, actuator=dataclasses.replace(
        j.actuator, gear_ratio=2 * j.actuator.gear_ratio)) for j in m.joints))
    assert with_table1(doc, geared) is doc
    header = tune_header(geared, traj, doc, "everywhere")
    assert "paper" not in header.lower() and "Table 1" not in header and "at J_eff,min" in header
