"""Flight files (sdt_sym/model/flight.py) and the bundled flights (sdt_sym/model/flight_profiles.py)."""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import cumulative_simpson
from scipy.spatial.transform import Rotation

from sdt_sym.model.flight import (BUNDLED_FLIGHTS, FlightError, bundled_flights, flight_csv, load_flight,
                                  parse_flight)
from sdt_sym.model.flight_profiles import PROFILES, flight_of

G0 = 9.80665
HEADER = "t_s,Gx_H_g,Gy_H_g,Gz_H_g,roll_rate_H_deg_s,pitch_rate_H_deg_s,yaw_rate_H_deg_s"


def test_bundled_files_are_what_the_profiles_make():
    assert bundled_flights() == sorted(PROFILES)
    for name in PROFILES:
        assert (BUNDLED_FLIGHTS / f"{name}.csv").read_text() == flight_csv(flight_of(name)), (
            f"{name}.csv is stale: python -m sdt_sym.model.flight_profiles")


@pytest.mark.parametrize("name", sorted(PROFILES))
def test_bundled_rates_agree_with_the_attitude(name):
    """The body rates of the file against the derivative of its own attitude: skew(omega) = R^T dR/dt,
    R from scipy's Z-Y-X Euler angles, dR/dt by central differences."""
    f = load_flight(name)
    R = Rotation.from_euler("ZYX", f.attitude[:, ::-1]).as_matrix()
    h = np.diff(f.t)[0]
    dR = (R[2:] - R[:-2]) / (2 * h)
    W = np.einsum("kji,kjl->kil", R[1:-1], dR)
    omega = np.column_stack([W[:, 2, 1], W[:, 0, 2], W[:, 1, 0]])
    # central differences of smooth steps at 20 Hz: error O(h^2 omega''') , a few 1e-4 rad/s
    assert np.max(np.abs(omega - f.omega_H[1:-1])) < 2e-3


@pytest.mark.parametrize("name", sorted(PROFILES))
def test_bundled_specific_force_flies_the_aircraft_along_its_nose(name):
    """Integrating the file's own acceleration a = g0 R f + g_N (level frame, z down) from the profile's
    initial velocity gives a velocity that stays in the aircraft's plane of symmetry (no sideslip: the
    flight is coordinated) at the profile's angle of attack below the nose, and a level flight stays
    level."""
    prof = PROFILES[name]
    f = load_flight(name)
    R = Rotation.from_euler("ZYX", f.attitude[:, ::-1]).as_matrix()
    a = G0 * np.einsum("kij,kj->ki", R, f.f_H) + np.array([0.0, 0.0, G0])
    v0 = prof.speed[0] * np.array([math.cos(math.radians(prof.gamma[0])), 0.0, -math.sin(math.radians(prof.gamma[0]))])
    v = v0 + cumulative_simpson(a, x=f.t, axis=0, initial=0.0)
    v_body = np.einsum("kji,kj->ki", R, v)
    speed = np.linalg.norm(v, axis=1)
    moving = speed > 5.0
    assert np.max(np.abs(v_body[moving, 1]) / speed[moving]) < 1e-3          # sideslip below 0.06 deg
    alpha = np.degrees(np.arctan2(v_body[moving, 2], v_body[moving, 0]))
    assert np.min(alpha) > -0.1 and np.max(alpha) < max(s[2] if isinstance(s, tuple) else s for s in prof.alpha) + 0.1
    if prof.gamma == (0.0,):
        assert np.max(np.abs(v[:, 2])) < 0.05                                 # level: no climb or sink, m/s
    # the G level of a steady coordinated level turn at bank phi is 1 / cos(phi)
    if name == "level_turn":
        mid = (f.t > 12) & (f.t < 24)
        assert np.allclose(np.linalg.norm(f.f_H[mid], axis=1), 1 / math.cos(math.radians(30.0)), atol=1e-6)


def test_aircraft_state_log_is_converted():
    """A steady level turn at 30 deg bank logged as attitude, body rates and body acceleration: the
    specific force in body axes is (0, 0, -1 / cos phi) g (the coordinated turn's closed form)."""
    phi, V = math.radians(30.0), 100.0
    turn = G0 * math.tan(phi) / V
    rows = []
    for k in range(5):
        t = 0.1 * k
        psi = turn * t
        a_n = V * turn * np.array([-math.sin(psi), math.cos(psi), 0.0])     # toward the turn's centre
        Rm = Rotation.from_euler("ZYX", [psi, 0.0, phi]).as_matrix()
        a_b = Rm.T @ a_n
        rows.append(f"{t},{math.degrees(phi)},0,{math.degrees(psi)},0,{math.degrees(turn * math.sin(phi))},"
                    f"{math.degrees(turn * math.cos(phi))},{a_b[0]},{a_b[1]},{a_b[2]}")
    text = "t_s,roll_deg,pitch_deg,yaw_deg,p_deg_s,q_deg_s,r_deg_s,ax_m_s2,ay_m_s2,az_m_s2\n" + "\n".join(rows)
    fl = parse_flight(text, "log.csv")
    assert fl.kind == "aircraft"
    assert np.allclose(fl.f_H, [0.0, 0.0, -1 / math.cos(phi)], atol=1e-12)
    assert np.allclose(fl.g_vector[:, 2], 1 / math.cos(phi))
    assert np.allclose(np.degrees(fl.omega_H[:, 2]), math.degrees(turn * math.cos(phi)))


def test_round_trip():
    fl = flight_of("leans")
    back = parse_flight("\ufeff" + flight_csv(fl).replace("\n", "\r\n"), "x.csv")    # a BOM and CRLF, as spreadsheets write
    assert back.title == fl.title
    for a, b in ((back.t, fl.t), (back.f_H, fl.f_H), (back.omega_H, fl.omega_H), (back.attitude, fl.attitude)):
        assert np.allclose(a, b, rtol=1e-10, atol=1e-12)


def _rows(*lines):
    return HEADER + "\n" + "\n".join(lines) + "\n"


@pytest.mark.parametrize("text, expected", [
    ("t_s,Gx_H_g,Gy_H_g,Gz_H_g,roll_rate_H_deg_s,pitch_rate_H_deg_s\n0,0,0,1,0,0\n1,0,0,1,0,0\n",
     ["f.csv: line 1: missing column 'yaw_rate_H_deg_s'"]),
    (HEADER + ",Gz_H\n0,0,0,1,0,0,0,1\n",
     ["f.csv: line 1: unknown column 'Gz_H'"]),
    (_rows("0,0,0,1,0,0,0", "0.1,0,0,1,0,0,0", "0.1,0,0,1,0,0,0"),
     ["f.csv: line 4, column 't_s': time 0.1 s does not increase (the row before has 0.1 s)"]),
    (_rows("0,0,0,1,0,0,0", "0.1,0,nan,1,0,0,0"),
     ["f.csv: line 3, column 'Gy_H_g': nan is not a finite number"]),
    (_rows("0,0,0,1,0,0,0", "0.1,0,0,1,0,0,900"),
     ["f.csv: line 3, column 'yaw_rate_H_deg_s': 900 deg/s is outside what an aircraft or a pilot gives "
      "(-720 to 720 deg/s; docs/flight-format.md)"]),
    (_rows("0,0,0,1,0,0,0", "0.1,0,0,22,0,0,0", "0.2,0,0,x,0,0,0"),
     ["f.csv: line 3, column 'Gz_H_g': 22 g is outside what an aircraft or a pilot gives "
      "(-15 to 15 g; docs/flight-format.md)",
      "f.csv: line 4, column 'Gz_H_g': 'x' is not a number"]),
    (_rows("0,0,0,1,0,0,0", "0.1,0,0,1,0,0"),
     ["f.csv: line 3: 6 values; the header names 7 columns"]),
    (_rows("0,0,0,1,0,0,0"), ["f.csv: 1 data row; a flight needs at least 2"]),
    (HEADER + ",roll_deg\n0,0,0,1,0,0,0,0\n1,0,0,1,0,0,0,0\n",
     ["f.csv: line 1: the attitude needs all of roll_deg, pitch_deg, yaw_deg; missing pitch_deg, yaw_deg"]),
    ("# only comments\n", ["f.csv: no header line: the first line that is not a comment names the columns "
                           "(docs/flight-format.md)"]),
])
def test_bad_flight_one_line_per_problem(text, expected):
    with pytest.raises(FlightError) as exc:
        parse_flight(text, "f.csv")
    lines = exc.value.problems
    assert len(lines) == len(expected)
    for line, want in zip(lines, expected):
        assert line.startswith(want), line


def test_unknown_column_hint_and_bundled_name(tmp_path):
    with pytest.raises(FlightError) as exc:
        parse_flight(HEADER.replace("Gz_H_g", "Gz_g") + "\n0,0,0,1,0,0,0\n1,0,0,1,0,0,0\n", "f.csv")
    assert exc.value.problems == ["f.csv: line 1: unknown column 'Gz_g' (did you mean 'Gz_H_g'?)"]
    with pytest.raises(FlightError) as exc:
        load_flight("lean")
    assert "did you mean 'leans'" in str(exc.value)
    with pytest.raises(FlightError) as exc:
        load_flight(tmp_path)                       # a folder
    assert str(exc.value).startswith(f"{tmp_path}: the flight file is a folder")


# ----------------------------------------------------------------------------- hostile flight files (hypothesis)
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from sdt_sym.model.flight import LIMITS, MAX_STEP  # noqa: E402

_SMALL = "\n".join((BUNDLED_FLIGHTS / "leans.csv").read_text().splitlines()[:60]) + "\n"


@st.composite
def _mutated(draw):
    """The first rows of a bundled flight with a few cells or bytes replaced, inserted or deleted."""
    text = _SMALL
    for _ in range(draw(st.integers(1, 4))):
        kind = draw(st.sampled_from(["cell", "byte", "cut", "line"]))
        if kind == "cell":
            lines = text.splitlines()
            if len(lines) < 4:
                continue
            i = draw(st.integers(3, len(lines) - 1))
            cells = lines[i].split(",")
            j = draw(st.integers(0, len(cells) - 1))
            cells[j] = draw(st.sampled_from(["nan", "inf", "-inf", "1e308", "-1e400", "", "x", "1" * 400, "0x10",
                                             "1e-320", "16", "-16", "721", "100", "-91", "0", "1e5"]))
            lines[i] = ",".join(cells)
            text = "\n".join(lines) + "\n"
        elif kind == "byte" and text:
            k = draw(st.integers(0, len(text) - 1))
            text = text[:k] + draw(st.sampled_from([",", "\n", "#", "\x00", "é", "-", ".", "9", ""])) + text[k + 1:]
        elif kind == "cut":
            text = text[:draw(st.integers(0, len(text)))]
        else:
            lines = text.splitlines()
            if len(lines) > 3:
                i = draw(st.integers(3, len(lines) - 1))
                lines.insert(i, lines[i])                      # a row twice: time does not increase
                text = "\n".join(lines) + "\n"
    return text


@settings(max_examples=40, derandomize=True, database=None, deadline=2000,
          suppress_health_check=[HealthCheck.too_slow])
@given(_mutated())
def test_mutated_flight_is_refused_in_lines_or_valid(text):
    """Either one line per problem, each naming the file, or a flight that keeps every promise of the
    format: finite, time increasing by steps of at most 1 s, every value within its limits."""
    try:
        fl = parse_flight(text, "m.csv")
    except FlightError as exc:
        assert exc.problems and all(p.startswith("m.csv: ") and "\n" not in p for p in exc.problems)
        return
    assert len(fl.t) >= 2 and np.all(np.diff(fl.t) > 0) and np.all(np.diff(fl.t) <= MAX_STEP)
    for a in (fl.f_H, fl.omega_H) + ((fl.attitude,) if fl.attitude is not None else ()):
        assert np.all(np.isfinite(a))
    assert np.all(np.abs(fl.g_vector) <= LIMITS["Gx_H_g"][1])
    assert np.all(np.abs(np.degrees(fl.omega_H)) <= LIMITS["roll_rate_H_deg_s"][1] * (1 + 1e-12))
    assert np.all(np.linalg.norm(fl.f_H, axis=1) >= 1e-3)
