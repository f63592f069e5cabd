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
    assert data[0, 0] == 0.0 and data[-1, 0] == pytest.approx(4.0 + opt.runout)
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
