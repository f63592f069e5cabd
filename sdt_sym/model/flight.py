"""Flight files: what a pilot's head experienced in a flight, as a checked table (docs/flight-format.md).

A flight file is CSV (UTF-8, comma-separated, ``#`` lines are comments, ``# title: ...`` names it), one
header line and one row per sample, in one of two kinds told apart by its header:

* a **head flight**: ``t_s``, the G vector ``Gx_H_g``, ``Gy_H_g``, ``Gz_H_g`` (g, head frame H: x forward,
  y right, z head to seat; +Gx forward, +Gy right, +Gz headward, +1 Gz for a pilot at rest) and the roll,
  pitch and yaw rates ``roll_rate_H_deg_s``, ``pitch_rate_H_deg_s``, ``yaw_rate_H_deg_s`` (deg/s, about x,
  y, z of H); optionally the attitude of H relative to the local level (x north, y east, z down),
  aerospace Z-Y-X, ``roll_deg``, ``pitch_deg``, ``yaw_deg`` (all three or none).  The columns are those of
  ``sdt-gen trajectory --cues-csv`` of the same name;
* an **aircraft state log**: ``t_s``, ``roll_deg``, ``pitch_deg``, ``yaw_deg`` (attitude of the body axes,
  Z-Y-X), the body rates ``p_deg_s``, ``q_deg_s``, ``r_deg_s`` and the aircraft's acceleration relative to
  the ground ``ax_m_s2``, ``ay_m_s2``, ``az_m_s2`` (m/s^2, body axes x forward, y right, z down, gravity
  not included); the pilot's head frame is taken as the body axes (head at the reference point,
  sitting upright), and the reader converts it: ``f_H = (a_B - R^T g_N) / g0`` with ``R`` the attitude's
  rotation (body to level), ``g_N = (0, 0, g0)``, ``g0`` = :data:`STANDARD_GRAVITY`.

:func:`load_flight` reads either into one :class:`Flight`; every problem is one line naming the file, the
line and the column (:class:`FlightError`, an :class:`sdt_sym.model.reader.InputError`): a missing or unknown
column (with a "did you mean"), a value that is not a number or not finite, time not strictly increasing,
and values outside what an aircraft or a human gives (:data:`LIMITS`).  :func:`flight_csv` writes a
:class:`Flight` as a head flight file, which :func:`load_flight` reads back; :func:`from_state` is the
aircraft state's conversion.  Plain Python and numpy.
"""
from __future__ import annotations

import difflib
import io
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from sdt_sym.model.reader import InputError
from sdt_sym.text import short

__all__ = ["AIRCRAFT_COLUMNS", "ATTITUDE_COLUMNS", "BUNDLED_FLIGHTS", "Flight", "FlightError", "HEAD_COLUMNS",
           "LIMITS", "MAX_FLIGHT_BYTES", "MAX_ROWS", "STANDARD_GRAVITY", "attitude_matrices", "bundled_flights",
           "flight_csv", "from_state", "load_flight", "parse_flight"]

#: Standard gravity, m/s^2: the unit g of a flight file.
STANDARD_GRAVITY = 9.80665
#: Largest flight file read, bytes; most rows.
MAX_FLIGHT_BYTES = 32 * 1024 * 1024
MAX_ROWS = 500_000
#: At most this many problem lines are listed; the rest are counted in one more line.
MAX_PROBLEMS = 20
BUNDLED_FLIGHTS = Path(__file__).resolve().parent.parent / "flights"

#: The head flight's columns, in the order :func:`flight_csv` writes them: name, unit.
HEAD_COLUMNS = (("t_s", "s"), ("Gx_H_g", "g"), ("Gy_H_g", "g"), ("Gz_H_g", "g"),
                ("roll_rate_H_deg_s", "deg/s"), ("pitch_rate_H_deg_s", "deg/s"), ("yaw_rate_H_deg_s", "deg/s"))
ATTITUDE_COLUMNS = (("roll_deg", "deg"), ("pitch_deg", "deg"), ("yaw_deg", "deg"))
#: The aircraft state log's columns.
AIRCRAFT_COLUMNS = (("t_s", "s"),) + ATTITUDE_COLUMNS + (
    ("p_deg_s", "deg/s"), ("q_deg_s", "deg/s"), ("r_deg_s", "deg/s"),
    ("ax_m_s2", "m/s^2"), ("ay_m_s2", "m/s^2"), ("az_m_s2", "m/s^2"))

#: What an aircraft or a human gives, per column: (lowest, highest).  G: the human limits of
#: aerospace medicine are about +9 Gz sustained with a G suit and far less in -Gz; 15 g in any
#: component is beyond any manned aircraft's structural limit (+9/-3 g for fighters) and any sustained
#: human exposure.  Rates: 720 deg/s is twice the fastest aerobatic roll rates (about 400 deg/s).
#: Attitude: roll within a half turn, pitch within +-90 deg (Z-Y-X), heading unwrapped up to 100 turns.
#: Acceleration relative to the ground: 15 g.  Time: finite, at most a day; a step at most 1 s
#: (the perception model's canals and the washout need the motion resolved).
LIMITS = {
    "t_s": (-86400.0, 86400.0),
    "Gx_H_g": (-15.0, 15.0), "Gy_H_g": (-15.0, 15.0), "Gz_H_g": (-15.0, 15.0),
    "roll_rate_H_deg_s": (-720.0, 720.0), "pitch_rate_H_deg_s": (-720.0, 720.0), "yaw_rate_H_deg_s": (-720.0, 720.0),
    "p_deg_s": (-720.0, 720.0), "q_deg_s": (-720.0, 720.0), "r_deg_s": (-720.0, 720.0),
    "roll_deg": (-180.0, 180.0), "pitch_deg": (-90.0, 90.0), "yaw_deg": (-36000.0, 36000.0),
    "ax_m_s2": (-147.1, 147.1), "ay_m_s2": (-147.1, 147.1), "az_m_s2": (-147.1, 147.1),
}
MAX_STEP = 1.0
MAX_DURATION = 3600.0


class FlightError(InputError):
    """A flight file was rejected: one line per problem, each naming the file, the line and the column."""


@dataclass(frozen=True)
class Flight:
    """A flight as the pilot's head experienced it, sampled at ``t`` (N,) s, in the head frame H
    (x forward, y right, z head to seat).

    ``f_H`` (N, 3): the specific force at the head, g, the vector the otoliths sense and
    :func:`sdt_sym.control.perception.perceive` takes: ``f_H = (Gx, Gy, -Gz)``, (0, 0, -1) at rest.
    ``g_vector`` gives the G vector (Gx, Gy, Gz) of the file.  ``omega_H`` (N, 3): roll, pitch and yaw
    rates about x, y, z of H, rad/s.  ``attitude`` (N, 3) or None: roll, pitch, heading of H relative to
    the local level (x north, y east, z down), Z-Y-X, rad.  ``kind``: ``"head"`` or ``"aircraft"`` (an
    aircraft state log, converted by :func:`from_state`).  ``source``: the file as shown in messages.
    """

    t: np.ndarray
    f_H: np.ndarray
    omega_H: np.ndarray
    attitude: np.ndarray | None = None
    title: str = ""
    source: str = ""
    kind: str = "head"
    name: str = field(default="")

    @property
    def g_vector(self) -> np.ndarray:
        """(Gx, Gy, Gz) in g: (f.x, f.y, -f.z), +1 Gz at rest."""
        return self.f_H * np.array([1.0, 1.0, -1.0])

    @property
    def duration(self) -> float:
        return float(self.t[-1] - self.t[0])

    @property
    def true_down(self) -> np.ndarray | None:
        """(N, 3) the direction of gravity in H from the attitude, (-sin theta, sin phi cos theta,
        cos phi cos theta); None without attitude."""
        if self.attitude is None:
            return None
        r, p = self.attitude[:, 0], self.attitude[:, 1]
        return np.column_stack([-np.sin(p), np.sin(r) * np.cos(p), np.cos(r) * np.cos(p)])


def attitude_matrices(attitude: np.ndarray) -> np.ndarray:
    """(N, 3, 3) rotations R = Rz(yaw) Ry(pitch) Rx(roll) (body or head axes in the level frame) of
    (N, 3) roll, pitch, yaw in rad."""
    a = np.asarray(attitude, dtype=float)
    cr, sr = np.cos(a[:, 0]), np.sin(a[:, 0])
    cp, sp = np.cos(a[:, 1]), np.sin(a[:, 1])
    cy, sy = np.cos(a[:, 2]), np.sin(a[:, 2])
    R = np.empty((a.shape[0], 3, 3))
    R[:, 0, 0], R[:, 0, 1], R[:, 0, 2] = cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr
    R[:, 1, 0], R[:, 1, 1], R[:, 1, 2] = sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr
    R[:, 2, 0], R[:, 2, 1], R[:, 2, 2] = -sp, cp * sr, cp * cr
    return R


def from_state(attitude: np.ndarray, accel_body: np.ndarray, g0: float = STANDARD_GRAVITY) -> np.ndarray:
    """The specific force (N, 3) in g in body axes of an aircraft with ``attitude`` (N, 3) rad (Z-Y-X,
    relative to the local level, z down) and acceleration relative to the ground ``accel_body`` (N, 3)
    m/s^2 in body axes: ``(a_B - R^T (0, 0, g0)) / g0``."""
    R = attitude_matrices(attitude)
    g_body = R[:, 2, :] * g0                   # R^T (0, 0, g0): the third row of R, times g0
    return (np.asarray(accel_body, dtype=float) - g_body) / g0


def _problem_lines(source: str, problems: list[str]) -> list[str]:
    if len(problems) > MAX_PROBLEMS:
        more = len(problems) - MAX_PROBLEMS
        problems = problems[:MAX_PROBLEMS] + [f"{source}: ... and {more} more problem{'s' * (more > 1)}"]
    return problems


def parse_flight(text: str, source: str = "<flight>", name: str = "") -> Flight:
    """The :class:`Flight` of a flight file's text (module docstring); :class:`FlightError` otherwise."""
    problems: list[str] = []

    def err(where: str, msg: str) -> None:
        problems.append(f"{source}: {where + ': ' if where else ''}{msg}")

    title = ""
    header: list[str] | None = None
    header_line = 0
    rows: list[tuple[int, list[str]]] = []
    if text.startswith("\ufeff"):                  # a byte-order mark some spreadsheets write
        text = text[1:]
    for number, line in enumerate(text.splitlines(), start=1):
        stripped = line.strip()
        if not stripped:
            continue
        if stripped.startswith("#"):
            body = stripped[1:].strip()
            if header is None and body.lower().startswith("title:"):
                title = body[6:].strip()
                if len(title) > 200 or any(not c.isprintable() for c in title):
                    err(f"line {number}", "the title must be one line of at most 200 printable characters")
                    title = ""
            continue
        if header is None:
            header, header_line = [c.strip() for c in stripped.split(",")], number
            continue
        if len(rows) >= MAX_ROWS:
            err(f"line {number}", f"more than {MAX_ROWS} rows; at most {MAX_ROWS} are read")
            raise FlightError(problems)
        rows.append((number, [c.strip() for c in stripped.split(",")]))
    if header is None:
        raise FlightError([f"{source}: no header line: the first line that is not a comment names the columns "
                           f"(docs/flight-format.md)"])
    head_names = [c for c, _ in HEAD_COLUMNS]
    att_names = [c for c, _ in ATTITUDE_COLUMNS]
    air_names = [c for c, _ in AIRCRAFT_COLUMNS]
    known = set(head_names) | set(air_names)
    where_h = f"line {header_line}"
    seen: set[str] = set()
    for col in header:
        if col in seen:
            err(where_h, f"column '{short(col)}' appears twice")
        seen.add(col)
    aircraft = any(c in header for c in ("p_deg_s", "q_deg_s", "r_deg_s", "ax_m_s2", "ay_m_s2", "az_m_s2"))
    expected = air_names if aircraft else head_names
    allowed = set(air_names) if aircraft else set(head_names) | set(att_names)
    hinted: set[str] = set()
    for col in header:
        if col not in allowed:
            near = difflib.get_close_matches(col, sorted(allowed - seen), n=1)
            hint = f" (did you mean '{near[0]}'?)" if near else ""
            kind = " in an aircraft state log" if aircraft and col in known else ""
            err(where_h, f"unknown column '{short(col)}'{kind}{hint}")
            hinted.update(near)              # one problem, one line: the hint names the missing column
    for col in expected:
        if col not in header and col not in hinted:
            err(where_h, f"missing column '{col}'" + (" (an aircraft state log)" if aircraft else ""))
    if not aircraft:
        present = [c for c in att_names if c in header]
        if present and len(present) < 3:
            err(where_h, f"the attitude needs all of {', '.join(att_names)}; missing "
                         f"{', '.join(c for c in att_names if c not in header)}")
    if problems:
        raise FlightError(_problem_lines(source, problems))
    if len(rows) < 2:
        raise FlightError([f"{source}: {len(rows)} data row{'s' * (len(rows) != 1)}; a flight needs at least 2"])
    index = {c: i for i, c in enumerate(header)}
    cols = [c for c in header if c in allowed]
    data = np.full((len(rows), len(cols)), np.nan)
    for r, (number, cells) in enumerate(rows):
        if len(cells) != len(header):
            err(f"line {number}", f"{len(cells)} values; the header names {len(header)} columns")
            continue
        for j, col in enumerate(cols):
            cell = cells[index[col]]
            try:
                x = float(cell)
            except ValueError:
                err(f"line {number}, column '{col}'", f"'{short(cell)}' is not a number")
                continue
            if not math.isfinite(x):
                err(f"line {number}, column '{col}'", f"{cell} is not a finite number")
                continue
            lo, hi = LIMITS[col]
            if not lo <= x <= hi:
                unit = dict(HEAD_COLUMNS + AIRCRAFT_COLUMNS)[col]
                err(f"line {number}, column '{col}'", f"{x:g} {unit} is outside what an aircraft or a pilot gives "
                                                     f"({lo:g} to {hi:g} {unit}; docs/flight-format.md)")
                continue
            data[r, j] = x
    t = data[:, cols.index("t_s")]
    for r in range(1, len(rows)):
        if np.isfinite(t[r]) and np.isfinite(t[r - 1]):
            step = t[r] - t[r - 1]
            if step <= 0:
                err(f"line {rows[r][0]}, column 't_s'", f"time {t[r]:g} s does not increase (the row before has "
                                                       f"{t[r - 1]:g} s)")
            elif step > MAX_STEP:
                err(f"line {rows[r][0]}, column 't_s'", f"a step of {step:g} s from the row before; at most "
                                                       f"{MAX_STEP:g} s")
    if not problems and t[-1] - t[0] > MAX_DURATION:
        err(f"line {rows[-1][0]}, column 't_s'", f"the flight lasts {t[-1] - t[0]:g} s; at most {MAX_DURATION:g} s")
    if problems:
        raise FlightError(_problem_lines(source, problems))

    def get(names):
        return np.column_stack([data[:, cols.index(c)] for c in names])

    if aircraft:
        attitude = np.radians(get(att_names))
        f = from_state(attitude, get(["ax_m_s2", "ay_m_s2", "az_m_s2"]))
        omega = np.radians(get(["p_deg_s", "q_deg_s", "r_deg_s"]))
        for r in np.nonzero(np.abs(f).max(axis=1) > LIMITS["Gx_H_g"][1])[0]:
            err(f"line {rows[r][0]}, columns 'ax_m_s2', 'ay_m_s2', 'az_m_s2'",
                f"the specific force at the head is {np.abs(f[r]).max():g} g in one axis; at most "
                f"{LIMITS['Gx_H_g'][1]:g} g")
    else:
        g = get(["Gx_H_g", "Gy_H_g", "Gz_H_g"])
        f = g * np.array([1.0, 1.0, -1.0])
        omega = np.radians(get(["roll_rate_H_deg_s", "pitch_rate_H_deg_s", "yaw_rate_H_deg_s"]))
        attitude = np.radians(get(att_names)) if "roll_deg" in header else None
    for r in np.nonzero(np.linalg.norm(f, axis=1) < 1e-3)[0]:
        err(f"line {rows[r][0]}", "the specific force is zero (free fall): no vertical to perceive; the SDT "
                                  "cannot give it")
    if problems:
        raise FlightError(_problem_lines(source, problems))
    return Flight(t=t.copy(), f_H=f, omega_H=omega, attitude=attitude, title=title, source=source,
                  kind="aircraft" if aircraft else "head", name=name)


def bundled_flights() -> list[str]:
    """The names of the bundled flights (``sdt_sym/flights/*.csv``)."""
    return sorted(p.stem for p in BUNDLED_FLIGHTS.glob("*.csv"))


def load_flight(path: str | Path) -> Flight:
    """Read a flight file (module docstring), or a bundled flight by name (a string without ``/`` that
    does not end in ``.csv`` and names no existing file); :class:`FlightError` with one line per problem."""
    from sdt_sym.model.io import read_limited
    from sdt_sym.model.reader import ModelError

    p = Path(path)
    text_path = str(path)
    if not text_path.endswith(".csv") and "/" not in text_path and not p.exists():
        if text_path not in bundled_flights():
            near = difflib.get_close_matches(text_path, bundled_flights(), n=1)
            raise FlightError([f"no flight file '{short(text_path)}' and no bundled flight of that name"
                               + (f" (did you mean '{near[0]}'?)" if near else "")
                               + f"; bundled: {', '.join(bundled_flights())}"])
        p = BUNDLED_FLIGHTS / f"{text_path}.csv"
        display = f"flight '{text_path}'"
    else:
        display = text_path
    try:
        raw = read_limited(p, display, "flight file", MAX_FLIGHT_BYTES)
    except ModelError as exc:
        raise FlightError(exc.problems) from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise FlightError([f"{display}: not UTF-8 text ({exc.reason} at byte {exc.start})"]) from None
    return parse_flight(text, display, name=p.stem)


def flight_csv(flight: Flight) -> str:
    """``flight`` as a head flight file (12 significant digits), the title and the frame in comment lines;
    the attitude columns when the flight has an attitude."""
    deg = 180.0 / math.pi
    cols = [flight.t, flight.g_vector, flight.omega_H * deg]
    names = [c for c, _ in HEAD_COLUMNS]
    if flight.attitude is not None:
        cols.append(flight.attitude * deg)
        names += [c for c, _ in ATTITUDE_COLUMNS]
    buf = io.StringIO()
    if flight.title:
        buf.write(f"# title: {flight.title}\n")
    buf.write("# head frame H: x forward, y right, z head to seat; G vector (f_x, f_y, -f_z) in g, +1 Gz at rest; "
              "rates about x, y, z of H in deg/s; attitude of H relative to the local level (z down), Z-Y-X, deg; "
              "docs/flight-format.md\n")
    np.savetxt(buf, np.column_stack(cols), fmt="%.12g", delimiter=",", header=",".join(names), comments="")
    return buf.getvalue()
