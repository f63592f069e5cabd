"""The bundled flights (``sdt_sym/flights/*.csv``), made from kinematic flight descriptions.

Each profile (:data:`PROFILES`) describes a point-mass aircraft by its airspeed V(t), flight-path
angle gamma(t), bank angle mu(t) about the velocity and angle of attack alpha(t), each a chain of
smooth (quintic) steps between held values.  The flight is **coordinated** (no sideslip, the ball
centred): the track rate follows from the bank,

    chi_dot = tan(mu) (V gamma_dot + g0 cos gamma) / (V cos gamma)

(the lift, in the plane of the aircraft's symmetry, turns the velocity; Stevens, Lewis and Johnson,
*Aircraft Control and Simulation*, 3rd ed., 2016, sec. 2.5, the wind-axes force equations with zero
side force).  The velocity in the local level frame N (x north, y east, z down) is
``v = V (cos gamma cos chi, cos gamma sin chi, -sin gamma)`` and its derivative ``a`` is taken in
closed form from V_dot, gamma_dot and chi_dot; the body axes are the wind axes
``Rz(chi) Ry(gamma) Rx(mu)`` turned by alpha about y.  The pilot's head frame H is the body axes
(head at the reference point, sitting upright).  Then

* the specific force is ``f_H = R^T (a - g_N) / g0`` with ``g_N = (0, 0, g0)``;
* the body rates are those of the wind axes, ``p_w = mu_dot - chi_dot sin gamma``,
  ``q_w = gamma_dot cos mu + chi_dot sin mu cos gamma``, ``r_w = -gamma_dot sin mu + chi_dot cos mu
  cos gamma``, turned by alpha, plus ``alpha_dot`` about y;
* the attitude is the Z-Y-X roll, pitch and yaw of R.

chi is integrated from chi_dot on a 1 ms grid (trapezoidal rule) and the
file is sampled at 20 Hz.  ``python -m sdt_sym.model.flight_profiles`` rewrites the bundled files;
tests/model/test_flight.py checks that they are what this module makes and that their G and rates
agree with their own attitude and kinematics.  Plain Python and numpy.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sdt_sym.model.flight import BUNDLED_FLIGHTS, STANDARD_GRAVITY, Flight, attitude_matrices, flight_csv

__all__ = ["PROFILES", "Profile", "flight_of", "main", "profile_kinematics"]

#: Output sample step of a bundled flight, s.
STEP = 0.05


@dataclass(frozen=True)
class Profile:
    """A kinematic flight description.  Each of ``speed`` (m/s), ``gamma``, ``bank``, ``alpha`` (deg) is a
    start value then (t_start, duration, value) steps, each a quintic smooth step to ``value``."""

    title: str
    duration: float
    speed: tuple
    gamma: tuple = (0.0,)
    bank: tuple = (0.0,)
    alpha: tuple = (0.0,)


def _steps(spec, t):
    """Value, first and second derivative of a start value followed by quintic smooth steps."""
    x = np.full_like(t, float(spec[0]))
    xd, xdd = np.zeros_like(t), np.zeros_like(t)
    prev = float(spec[0])
    for t0, dur, val in spec[1:]:
        s = np.clip((t - t0) / dur, 0.0, 1.0)
        inside = (t > t0) & (t < t0 + dur)
        d = val - prev
        x += d * (10 * s**3 - 15 * s**4 + 6 * s**5)
        xd += np.where(inside, d * (30 * s**2 - 60 * s**3 + 30 * s**4) / dur, 0.0)
        xdd += np.where(inside, d * (60 * s - 180 * s**2 + 120 * s**3) / dur**2, 0.0)
        prev = val
    return x, xd, xdd


PROFILES: dict[str, Profile] = {
    # 100 m/s, level: roll into a 30 deg coordinated bank in 4 s, hold the turn 20 s (1.155 G, 3.3 deg/s
    # of turn), roll out in 4 s.
    "level_turn": Profile("coordinated level turn, 30 deg bank at 100 m/s: entry, 20 s hold, exit", 36.0,
                          speed=(100.0,), bank=(0.0, (4.0, 4.0, 30.0), (28.0, 4.0, 0.0)), alpha=(4.0,)),
    # 80 m/s: pitch into a 10 deg climb, roll into a 25 deg bank, hold, roll out and level off.
    "climbing_turn": Profile("climbing turn: 10 deg climb and 25 deg bank at 80 m/s, then level off", 50.0,
                             speed=(80.0,), gamma=(0.0, (3.0, 8.0, 10.0), (38.0, 10.0, 0.0)),
                             bank=(0.0, (8.0, 4.0, 25.0), (34.0, 4.0, 0.0)), alpha=(5.0,)),
    # The graveyard spiral: a bank entered below the roll threshold (0.4 deg/s^2 peak), the nose drops
    # and the speed builds; the pilot pulls (more G) without rolling level, the spiral tightens.
    "graveyard_spiral": Profile("graveyard spiral: unnoticed 40 deg bank, descent to -15 deg, speed 90 to 140 m/s",
                                60.0, speed=(90.0, (15.0, 40.0, 140.0)), gamma=(0.0, (15.0, 25.0, -15.0)),
                                bank=(0.0, (3.0, 25.0, 40.0), (30.0, 20.0, 55.0)), alpha=(4.0,)),
    # Take-off: about 0.3 g on average (0.5 g peak) along the runway to 70 m/s (26 s), rotation to 8 deg
    # alpha, a 7 deg climb
    # with the acceleration going on: the somatogravic pitch-up.
    "takeoff": Profile("take-off acceleration: 0.3 g ground roll to 70 m/s, rotation, climb while accelerating",
                       45.0, speed=(0.0, (2.0, 26.0, 70.0), (28.0, 17.0, 95.0)), gamma=(0.0, (28.0, 8.0, 7.0)),
                       alpha=(0.0, (26.0, 4.0, 8.0), (33.0, 6.0, 4.0))),
    # The leans: a roll into a 15 deg bank over 20 s (peak roll rate 1.4 deg/s, roll acceleration
    # 0.2 deg/s^2, below the canals' thresholds), a 25 s turn, then a brisk roll level in 3 s.
    "leans": Profile("the leans: unnoticed roll into a 15 deg bank at 100 m/s, turn, brisk roll level", 55.0,
                     speed=(100.0,), bank=(0.0, (3.0, 20.0, 15.0), (48.0, 3.0, 0.0)), alpha=(4.0,)),
}


def profile_kinematics(profile: Profile, t: np.ndarray):
    """The point-mass kinematics at ``t`` (module docstring): (attitude (N, 3) rad, body rates (N, 3)
    rad/s, acceleration in N (N, 3) m/s^2, velocity in N (N, 3) m/s).  ``t`` must start at 0 and be
    fine enough for chi's integral (the bundled files use a 1 ms grid)."""
    g0 = STANDARD_GRAVITY
    V, Vd, _ = _steps(profile.speed, t)
    gam, gamd, _ = (np.radians(x) for x in _steps(profile.gamma, t))
    mu, mud, _ = (np.radians(x) for x in _steps(profile.bank, t))
    al, ald, _ = (np.radians(x) for x in _steps(profile.alpha, t))
    Vs = np.maximum(V, 1e-9)
    chid = np.tan(mu) * (Vs * gamd + g0 * np.cos(gam)) / (Vs * np.cos(gam))
    chid = np.where(V > 1e-6, chid, 0.0)      # at rest on the runway, no turn
    chi = np.concatenate([[0.0], np.cumsum(0.5 * (chid[1:] + chid[:-1]) * np.diff(t))])
    cg, sg, cc, sc = np.cos(gam), np.sin(gam), np.cos(chi), np.sin(chi)
    v = np.column_stack([V * cg * cc, V * cg * sc, -V * sg])
    a = np.column_stack([Vd * cg * cc - V * sg * gamd * cc - V * cg * sc * chid,
                         Vd * cg * sc - V * sg * gamd * sc + V * cg * cc * chid,
                         -Vd * sg - V * cg * gamd])
    pw = mud - chid * sg
    qw = gamd * np.cos(mu) + chid * np.sin(mu) * cg
    rw = -gamd * np.sin(mu) + chid * np.cos(mu) * cg
    ca, sa = np.cos(al), np.sin(al)
    # omega_B = Ry(alpha)^T omega_W + (0, alpha_dot, 0)
    omega = np.column_stack([ca * pw - sa * rw, qw + ald, sa * pw + ca * rw])
    Rw = attitude_matrices(np.column_stack([mu, gam, chi]))
    Ry = np.zeros((len(t), 3, 3))
    Ry[:, 0, 0], Ry[:, 0, 2], Ry[:, 1, 1], Ry[:, 2, 0], Ry[:, 2, 2] = ca, sa, 1.0, -sa, ca
    R = Rw @ Ry
    roll = np.arctan2(R[:, 2, 1], R[:, 2, 2])
    pitch = np.arcsin(np.clip(-R[:, 2, 0], -1.0, 1.0))
    yaw = np.unwrap(np.arctan2(R[:, 1, 0], R[:, 0, 0]))
    return np.column_stack([roll, pitch, yaw]), omega, a, v


def flight_of(name: str) -> Flight:
    """The bundled flight ``name`` made from its profile, sampled every :data:`STEP` s."""
    prof = PROFILES[name]
    fine = 0.001
    n_out = int(round(prof.duration / STEP))
    per = int(round(STEP / fine))
    t = np.arange(n_out * per + 1) * fine
    att, omega, a, _ = profile_kinematics(prof, t)
    R = attitude_matrices(att)
    g_n = np.array([0.0, 0.0, STANDARD_GRAVITY])
    f = np.einsum("kji,kj->ki", R, a - g_n) / STANDARD_GRAVITY
    sl = slice(None, None, per)
    return Flight(t=np.round(t[sl], 9), f_H=f[sl], omega_H=omega[sl], attitude=att[sl], title=prof.title,
                  source=f"flight '{name}'", name=name)


def main() -> None:
    """Rewrite the bundled flight files from :data:`PROFILES`."""
    from sdt_sym.files import atomic_write

    for name in PROFILES:
        atomic_write(BUNDLED_FLIGHTS / f"{name}.csv", flight_csv(flight_of(name)))
        print(f"wrote {BUNDLED_FLIGHTS.name}/{name}.csv")


if __name__ == "__main__":
    main()
