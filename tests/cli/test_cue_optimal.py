"""`sdt-gen cue FLIGHT --method optimal|mpc`: the folder written, and an infeasible solve (exit 2, one line,
nothing written)."""
from __future__ import annotations

import json
import math
import re

import numpy as np
import pytest

from helpers import sdt_gen
from sdt_sym import load_model
from sdt_sym.control.cabin import forward_attitude, gimbal_chain
from sdt_sym.control.optimal_cueing import CueOptions
from sdt_sym.model.flight import Flight, flight_csv
from sdt_sym.model.robot import resolve_model_path

pytestmark = [pytest.mark.cc, pytest.mark.slow]


def roll_flight(path, seconds=4.0):
    """A roll at 10 deg/s for 1.5 s, then held, the G vector along the pilot's z (coordinated), 20 Hz."""
    t = np.arange(int(seconds / 0.05) + 1) * 0.05
    rate = np.where(t < 1.5, math.radians(10.0), 0.0)
    bank = np.radians(10.0) * np.clip(t, 0, 1.5)
    fl = Flight(t=t, f_H=np.column_stack([0 * t, 0 * t, -1 / np.cos(bank)]),
                omega_H=np.column_stack([rate, 0 * t, 0 * t]), title="roll in")
    path.write_text(flight_csv(fl))
    return path


@pytest.mark.parametrize("method", ["optimal", "mpc"])
def test_cue_method_writes_the_folder(tmp_path, method):
    flight = roll_flight(tmp_path / "roll.csv")
    proc = sdt_gen("cue", str(flight), "--method", method, "--out", "out", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    doc = json.loads((tmp_path / "out" / "score.json").read_text())
    assert doc["method"] == method and doc["closed_loop"]["status"] == "settled"
    assert any("IPOPT" in n for n in doc["notes"]) and f"sdt-gen: {method}: " in proc.stderr
    if method == "optimal":   # the default start: the machine at rest
        assert any(re.search(r"optimal cueing \(IPOPT, exact Hessian, started from rest\): ", n) for n in doc["notes"])
    if method == "mpc":       # the note gives the step solve times against the period
        assert re.search(r"99th percentile [0-9.]+ ms, max [0-9.]+ ms against the 50 ms period", proc.stderr)
    lines = (tmp_path / "out" / "trajectory.csv").read_text().splitlines()
    data = np.loadtxt(lines[1:], delimiter=",")
    opt = CueOptions()
    assert data[0, 0] == -opt.prerun and data[-1, 0] == pytest.approx(4.0 + opt.runout)   # the default pre-run
    np.testing.assert_allclose(np.diff(data[:, 0]), opt.sample, atol=1e-12)
    model = load_model("sdt")
    # the attitude columns are the joints' forward kinematics (Z-Y-X roll, pitch, heading of H in L)
    R = forward_attitude(model, gimbal_chain(model), data[::500, 1:5])
    roll, pitch = np.arctan2(R[:, 2, 1], R[:, 2, 2]), np.arcsin(-R[:, 2, 0])
    np.testing.assert_allclose(data[::500, 13], roll, atol=1e-9)
    np.testing.assert_allclose(data[::500, 14], pitch, atol=1e-9)
    # at rest at the end
    assert np.abs(data[-1, 5:13]).max() < 1e-6


def test_an_infeasible_solve_is_one_line_exit_2_nothing_written(tmp_path):
    """The SDT with its roll joint held between 85 and 89 deg, within the 10 deg lock margin."""
    path, _ = resolve_model_path("sdt")
    text = path.read_text()
    text = text.replace('offset = "pi/2"', 'offset = "pi/2"\nq_limits = [1.4835298641951802, 1.5533430342749532]', 1)
    (tmp_path / "near_lock.toml").write_text(text)
    flight = roll_flight(tmp_path / "roll.csv", seconds=1.0)
    proc = sdt_gen("cue", str(flight), "--model", str(tmp_path / "near_lock.toml"), "--method", "optimal", "--out",
                   "out", cwd=tmp_path)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "IPOPT returned Infeasible_Problem_Detected" in lines[0], proc.stderr
    assert "Traceback" not in proc.stderr and not (tmp_path / "out").exists()


def test_cue_optimal_writes_the_prerun(tmp_path):
    """--prerun 20: trajectory.csv starts at t_s = -20 at the boarding pose at rest (every joint at 0);
    every column of its rows checked by an independent computation: qd and qdd the time derivatives of q
    and qd (the quadrature rules exact for the plan's cubic), the attitude the joints' numpy forward kinematics, g_command and g_level
    from the arm's rate and acceleration at its radius; score.json says the score is over the flight only."""
    flight = roll_flight(tmp_path / "roll.csv", seconds=3.0)
    proc = sdt_gen("cue", str(flight), "--method", "optimal", "--prerun", "20", "--out", "out", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert "pre-run 20 s from the boarding pose at rest in 11 nodes at 2 s" in proc.stderr
    assert "trajectory from t = -20.000 s (a 20.000 s pre-run)" in proc.stdout
    lines = (tmp_path / "out" / "trajectory.csv").read_text().splitlines()
    header = lines[0].split(",")
    assert header[0] == "t_s" and header[13:] == ["roll_L_rad", "pitch_L_rad", "heading_L_rad", "g_command_g",
                                                  "g_level_g"]
    data = np.loadtxt(lines[1:], delimiter=",")
    t = data[:, 0]
    opt = CueOptions()
    assert t[0] == -20.0 and np.count_nonzero(t == 0.0) == 1 and t[-1] == pytest.approx(3.0 + opt.runout)
    np.testing.assert_allclose(np.diff(t), opt.sample, atol=1e-9)
    assert np.abs(data[0, 1:13]).max() < 1e-9                       # boarding pose (q = 0) at rest
    pre = t <= 0.0
    assert np.abs(data[pre, 1:5]).max() > 1e-3                       # and the pre-run moves
    q, qd, qdd = data[:, 1:5], data[:, 5:9], data[:, 9:13]
    # q is a cubic between samples (the samples fall on the plan's nodes): its increments are exactly the
    # Hermite rule's h (qd0 + qd1) / 2 - h^2 (qdd1 - qdd0) / 12, and qd's the trapezoid h (qdd0 + qdd1) / 2
    h = np.diff(t)[:, None]
    np.testing.assert_allclose(np.diff(q, axis=0), h * (qd[1:] + qd[:-1]) / 2 - h ** 2 * np.diff(qdd, axis=0) / 12,
                               atol=1e-10)
    np.testing.assert_allclose(np.diff(qd, axis=0), h * (qdd[1:] + qdd[:-1]) / 2, atol=1e-9)
    model = load_model("sdt")
    chain = gimbal_chain(model)
    R = forward_attitude(model, chain, q[::250])
    np.testing.assert_allclose(data[::250, 13], np.arctan2(R[:, 2, 1], R[:, 2, 2]), atol=1e-9)
    np.testing.assert_allclose(data[::250, 14], np.arcsin(-R[:, 2, 0]), atol=1e-9)
    heading = np.arctan2(R[:, 1, 0], R[:, 0, 0])
    np.testing.assert_allclose(np.angle(np.exp(1j * (data[::250, 15] - heading))), 0.0, atol=1e-9)
    radius, g0 = 3.0, float(np.linalg.norm(model.gravity))    # the arm radius (sdt_sym/models/sdt.toml: a = 3.0)
    assert chain.radius == radius
    g_cmd = np.hypot(1.0, qd[:, 0] ** 2 * radius / g0)
    np.testing.assert_allclose(data[:, 16], g_cmd, atol=1e-12)
    np.testing.assert_allclose(data[:, 17], np.hypot(g_cmd, qdd[:, 0] * radius / g0), atol=1e-12)
    doc = json.loads((tmp_path / "out" / "score.json").read_text())
    assert doc["trajectory"]["start_s"] == -20.0 and doc["trajectory"]["prerun_s"] == 20.0
    assert doc["score_over"].startswith("the flight only")
    assert doc["closed_loop"]["status"] == "settled"
