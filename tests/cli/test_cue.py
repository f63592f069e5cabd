"""`sdt-gen cue FLIGHT --out DIR`: the written folder, and bad input (exit 2, one line per problem, nothing written)."""
from __future__ import annotations

import importlib.util
import json
import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from helpers import sdt_gen
from sdt_sym import load_model
from sdt_sym.control.cabin import forward_attitude, gimbal_chain
from sdt_sym.model.flight import Flight, flight_csv
from sdt_sym.report.plots import CUEING_FIGURES

pytestmark = pytest.mark.cc


def short_flight(path, g_peak=1.0 / math.cos(math.radians(15.0)), seconds=8.0):
    """A roll into 15 deg of bank and out (coordinated: the G vector along the pilot's z), 20 Hz."""
    t = np.arange(int(seconds / 0.05) + 1) * 0.05
    s = lambda a, d: np.clip((t - a) / d, 0, 1)                                  # noqa: E731
    q = lambda x: 10 * x**3 - 15 * x**4 + 6 * x**5                               # noqa: E731
    dq = lambda x: 30 * x**2 - 60 * x**3 + 30 * x**4                             # noqa: E731
    up, down = s(1.0, 2.0), s(5.0, 2.0)
    shape = q(up) - q(down)
    rate = math.radians(15.0) * (dq(up) / 2.0 - dq(down) / 2.0)
    gz = 1.0 + (g_peak - 1.0) * shape
    fl = Flight(t=t, f_H=np.column_stack([0 * t, 0 * t, -gz]), omega_H=np.column_stack([rate, 0 * t, 0 * t]),
                title="roll in and out")
    path.write_text(flight_csv(fl))
    return path


@pytest.mark.slow
def test_cue_writes_the_trajectory_plots_and_score(tmp_path):
    flight = short_flight(tmp_path / "roll.csv")
    proc = sdt_gen("cue", str(flight), "--out", "out", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    out = tmp_path / "out"
    names = {p.name for p in out.iterdir()}
    assert names == {"trajectory.csv", "score.json", "sdt-gen-files.json"} | {f"{s}.png" for s, _ in CUEING_FIGURES}
    # the CSV of `sdt-gen trajectory --cabin`: the same header line
    ref = sdt_gen("trajectory", "--cabin", "leans", "--csv", "cabin.csv", "-q", cwd=tmp_path)
    assert ref.returncode == 0, ref.stderr
    lines = (out / "trajectory.csv").read_text().splitlines()
    assert lines[0] == (tmp_path / "cabin.csv").read_text().splitlines()[0]
    data = np.loadtxt(lines[1:], delimiter=",")
    # the joint angles give the attitude column (numpy forward kinematics of the DH frames)
    model = load_model("sdt")
    R = forward_attitude(model, gimbal_chain(model), data[::200, 1:5])
    want = Rotation.from_euler("ZYX", data[::200, 13:16][:, ::-1]).as_matrix()
    assert np.max(np.abs(R - want)) < 1e-9
    doc = json.loads((out / "score.json").read_text())
    assert doc["method"] == "washout" and doc["flight"]["title"] == "roll in and out"
    assert doc["closed_loop"]["status"] == "settled"
    assert set(doc["score"]) == {"perceived_roll_rate", "perceived_pitch_rate", "perceived_yaw_rate", "perceived_roll",
                                 "perceived_pitch", "Gx", "Gy", "Gz"}
    assert all(0.0 <= c["within_threshold"] <= 1.0 and c["peak"] >= c["rms"] >= 0 for c in doc["score"].values())
    margins = [j["torque_margin"] for j in doc["closed_loop"]["joints"].values()]
    assert all(0 < m <= 1 for m in margins) and min(margins) < 1
    assert "perceived roll rate [deg/s]" in proc.stdout and "torque margin [%]" in proc.stdout


def test_bad_flight_is_one_line_per_problem_and_nothing_written(tmp_path):
    bad = tmp_path / "bad.csv"
    bad.write_text("t_s,Gx_H_g,Gy_H_g,Gz_H_g,roll_rate_H_deg_s,pitch_rate_H_deg_s,yaw_rate\n"
                   "0,0,0,1,0,0,0\n")
    proc = sdt_gen("cue", str(bad), "--out", "out", cwd=tmp_path)
    assert proc.returncode == 2
    assert proc.stderr.splitlines() == [
        f"{bad}: line 1: unknown column 'yaw_rate' (did you mean 'yaw_rate_H_deg_s'?)"]
    bad.write_text("t_s,Gx_H_g,Gy_H_g,Gz_H_g,roll_rate_H_deg_s,pitch_rate_H_deg_s,yaw_rate_H_deg_s\n"
                   "0,0,0,1,0,0,0\n0.1,0,nan,1,0,0,0\n0.1,0,0,30,0,0,0\n")
    proc = sdt_gen("cue", str(bad), "--out", "out", cwd=tmp_path)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    lines = proc.stderr.splitlines()
    assert len(lines) == 3
    assert lines[0].startswith(f"{bad}: line 3, column 'Gy_H_g': nan")
    assert lines[1].startswith(f"{bad}: line 4, column 'Gz_H_g': 30 g is outside")
    assert lines[2].startswith(f"{bad}: line 4, column 't_s': time 0.1 s does not increase")
    assert not (tmp_path / "out").exists()


@pytest.mark.slow
def test_washout_asking_beyond_a_rating_is_limited(tmp_path):
    """Washout parameters that ask the arm for more than its motor gives: the washout scales the arm's
    acceleration down until every rating holds, and says so; the closed loop settles."""
    flight = short_flight(tmp_path / "g.csv", g_peak=2.5, seconds=6.0)
    (tmp_path / "w.toml").write_text("arm_accel_max = 3.0\ng_deadband = 0.0\narm_smoothing = 20.0\n")
    proc = sdt_gen("cue", str(flight), "--washout", "w.toml", "--out", "out", cwd=tmp_path)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "onset gain" in proc.stderr and "to keep the limits and ratings" in proc.stderr
    doc = json.loads((tmp_path / "out" / "score.json").read_text())
    assert doc["closed_loop"]["status"] == "settled"
    assert all(j["torque_margin"] > 0 for j in doc["closed_loop"]["joints"].values())


def test_option_errors(tmp_path):
    flight = short_flight(tmp_path / "f.csv")
    (tmp_path / "w.toml").write_text("tilt_max = 99\n")
    proc = sdt_gen("cue", str(flight), "--washout", "w.toml", "--out", "out", cwd=tmp_path)
    assert proc.returncode == 2 and proc.stderr.splitlines() == ["w.toml: tilt_max: 99 is outside 0 to 80 deg"]
    proc = sdt_gen("cue", str(flight), "--method", "mpc", "--washout", "w.toml", "--out", "out", cwd=tmp_path)
    assert proc.returncode == 2 and len(proc.stderr.splitlines()) == 1 and "--washout" in proc.stderr
    proc = sdt_gen("cue", str(flight), "--model", "planar_2r", "--out", "out", cwd=tmp_path)
    assert proc.returncode == 2 and proc.stderr.splitlines() == [
        "planar_2r: not a planetary arm with a yaw-roll-pitch gimbal (the SDT's structure): 2 joints (revolute, "
        "revolute); four revolute joints are needed"], proc.stderr
    proc = sdt_gen("cue", "nosuchflight", "--out", "out", cwd=tmp_path)
    assert proc.returncode == 2 and "no bundled flight" in proc.stderr and len(proc.stderr.splitlines()) == 1
    if importlib.util.find_spec("sdt_sym.control.optimal_cueing") is None:
        proc = sdt_gen("cue", str(flight), "--method", "optimal", "--out", "out", cwd=tmp_path)
        assert proc.returncode == 2 and proc.stderr.splitlines() == [
            "sdt-gen: cueing method 'optimal' is not available in this installation "
            "(sdt_sym.control.optimal_cueing:optimal_cue)"]
    assert not (tmp_path / "out").exists()


BAD_PRERUN = "cueing option prerun must be a number of seconds in [0, 600], not "


@pytest.mark.parametrize("value, why", [("abc", "'abc' is not a number of seconds"),
                                        ("nan", "'nan' is not a number of seconds"),
                                        ("-1", BAD_PRERUN + "-1.0"), ("601", BAD_PRERUN + "601.0")])
def test_a_bad_prerun_is_one_line_exit_2_nothing_written(tmp_path, value, why):
    """--prerun (docs/cueing.md): outside [0, 600] s or not a number, one line and exit 2 before any solve."""
    flight = short_flight(tmp_path / "f.csv")
    proc = sdt_gen("cue", str(flight), "--method", "optimal", "--prerun", value, "--out", "out", cwd=tmp_path)
    assert proc.returncode == 2 and proc.stderr.splitlines() == [f"sdt-gen: --prerun: {why}"], proc.stderr
    assert not (tmp_path / "out").exists()


def test_prerun_with_the_washout_is_one_line_exit_2(tmp_path):
    flight = short_flight(tmp_path / "f.csv")
    proc = sdt_gen("cue", str(flight), "--prerun", "10", "--out", "out", cwd=tmp_path)
    assert proc.returncode == 2 and proc.stderr.splitlines() == [
        "sdt-gen: --prerun sets the optimal and MPC cueing's pre-run; --method washout has none"], proc.stderr
    assert not (tmp_path / "out").exists()
