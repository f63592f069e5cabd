"""Pilot cues along a motion: what the otoliths and the semicircular canals sense.

For a model with a head point (the SDT's ``pilot_head`` on the cabin link ``pitch``)
and a sampled motion, :func:`pilot_cues` gives, in the head frame (the frame of the
link the point is fixed to):

* the specific force at the head in g, ``f = R^T (a - gravity) / g0``, with ``a`` the
  point's base-frame acceleration from the generated point kinematics and ``g0`` the
  magnitude of the model's gravity (so a pilot at rest reads 1 g); its magnitude is
  the G level, and the G level's time derivative the onset rate in g/s;
* the head's angular velocity ``R^T omega`` and angular acceleration ``R^T omega_dot``
  (the derivative of the head-frame angular velocity equals the base-frame angular
  acceleration rotated into the head frame), from the link frames of the model's
  DH table or URDF placements (:mod:`sdt_sym.model.frames`):
  ``omega_i = omega_{i-1} + qd_i z_i``,
  ``omega_dot_i = omega_dot_{i-1} + qdd_i z_i + omega_{i-1} x qd_i z_i``.

:func:`classify` compares each segment of the motion with perception thresholds
(:class:`Thresholds`, cited defaults) and says whether the canals and the
otoliths get a sub-threshold (unnoticed) or a supra-threshold stimulus in it.
"""
from __future__ import annotations

import io
import math
from dataclasses import dataclass

import numpy as np

from sdt_sym.model.frames import link_transforms

__all__ = ["Cues", "SegmentCue", "Thresholds", "classify", "cues_csv", "head_point", "pilot_cues"]

#: Standard gravity, m/s^2: the unit g of a model without gravity.
STANDARD_GRAVITY = 9.80665
#: Samples per block in :func:`pilot_cues` (about 10 MB of frames each).
CHUNK = 50_000


@dataclass(frozen=True)
class Thresholds:
    """Perception thresholds (defaults cited; every value > 0 and finite).

    ``angular_acceleration`` (rad/s^2): 2 deg/s^2, the figure below which a sustained
    rotation is taken to go unnoticed in spatial-disorientation training (the "leans").
    It matches Mulder's law, a velocity change of about 2 to 2.5 deg/s within a few
    seconds going unperceived (US Army aviation training text AV0593, "Spatial
    disorientation and vestibular illusions"), and the direction-detection
    thresholds of Benson, Hutt and Brown (1989, Aviat. Space Environ. Med. 60:205-213)
    for 3.3 s cosine-bell rotations: peak velocity 1.5 deg/s in yaw, 2.04 in roll,
    2.07 in pitch.

    ``angular_velocity`` (rad/s): 1.5 deg/s, the lowest (yaw) of those thresholds of
    Benson, Hutt and Brown (1989).  A model's head axes need not be the body's
    axes, so the lowest per-axis value is applied to the magnitude.

    ``specific_force_change`` (g): 0.057 m/s^2, the lowest (y, interaural) of the
    linear-motion direction thresholds of Benson, Spencer and Stott (1986, Aviat.
    Space Environ. Med. 57:1088-1096): 0.063 (x), 0.057 (y), 0.154 (z) m/s^2 for 3 s
    cosine-bell movements.  Applied to the change of the G-vector from the start of
    a segment, which includes a tilt of the head relative to gravity.

    ``g_onset_rate`` (g/s): 0.1 g/s, the gradual onset rate (GOR) of centrifuge
    G-tolerance profiles (Burton 2001, SAFE Journal 29(1)); faster onsets are rapid.
    """

    angular_acceleration: float = math.radians(2.0)
    angular_velocity: float = math.radians(1.5)
    specific_force_change: float = 0.057 / STANDARD_GRAVITY
    g_onset_rate: float = 0.1

    def __post_init__(self):
        for name in ("angular_acceleration", "angular_velocity", "specific_force_change", "g_onset_rate"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
                raise ValueError(f"threshold {name} must be a finite number > 0, not {v!r}")


@dataclass(frozen=True)
class Cues:
    """Cues at the head point, sampled like the motion: ``t`` (K,); vectors (K, 3) in the head frame."""

    t: np.ndarray
    specific_force: np.ndarray        # g
    angular_velocity: np.ndarray      # rad/s
    angular_acceleration: np.ndarray  # rad/s^2
    point: str
    link: str

    @property
    def g_level(self) -> np.ndarray:
        """Magnitude of the specific force, g."""
        return np.linalg.norm(self.specific_force, axis=1)

    @property
    def onset_rate(self) -> np.ndarray:
        """Time derivative of the G level, g/s (central differences; one-sided at the ends)."""
        g = self.g_level
        if len(g) < 2:
            return np.zeros_like(g)
        return np.gradient(g, self.t)


@dataclass(frozen=True)
class SegmentCue:
    """Peaks of the cues within one segment and whether each sense gets a sub-threshold stimulus."""

    index: int
    name: str
    t_start: float
    t_end: float
    peak_angular_velocity: float      # rad/s, magnitude
    peak_angular_acceleration: float  # rad/s^2, magnitude
    peak_g: float                     # g
    peak_onset_rate: float            # g/s, magnitude
    peak_force_change: float          # g, |f(t) - f(t_start)|
    rotation_sub: bool                # canals: peak angular acceleration below the threshold
    force_sub: bool                   # otoliths: G-vector change below the threshold

    @property
    def sub_threshold(self) -> bool:
        return self.rotation_sub and self.force_sub


def head_point(model, name: str | None = None):
    """The model's head point: ``name``, else ``pilot_head``, else its only point."""
    by_name = {p.name: p for p in model.points}
    if name is not None:
        if name not in by_name:
            raise ValueError(f"model '{model.name}' has no point '{name}'; its points are "
                             f"{', '.join(by_name) or 'none'}")
        return by_name[name]
    if "pilot_head" in by_name:
        return by_name["pilot_head"]
    if len(by_name) == 1:
        return next(iter(by_name.values()))
    raise ValueError(f"model '{model.name}' has no point 'pilot_head'" + (
        f" and {len(by_name)} other points ({', '.join(by_name)}): name the head point" if by_name
        else " (pilot cues need a [[point]] on the cabin link)"))


def _link_frames(model, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray, last: int):
    """Rotation (K, 3, 3) of link ``last``'s frame and its angular velocity and acceleration (K, 3), base frame."""
    K = q.shape[0]
    R = np.broadcast_to(np.eye(3), (K, 3, 3)).copy()
    w = np.zeros((K, 3))
    wd = np.zeros((K, 3))

    def fixed(R, M):                 # R @ M for one constant 3x3 M (einsum: one pass, no BLAS threads)
        return np.einsum("kij,jl->kil", R, M)

    between = np.eye(3)              # the constant rotation from the last joint's Rz(q) to the next one's
    for i, (j, (pre, post)) in enumerate(zip(model.joints, link_transforms(model))):
        if i > last:
            break
        R = fixed(R, between @ pre[:3, :3])
        z = R[:, :, 2]
        if j.kind != "prismatic":
            wd = wd + qdd[:, i, None] * z + np.cross(w, qd[:, i, None] * z)
            w = w + qd[:, i, None] * z
            c, s = np.cos(q[:, i])[:, None], np.sin(q[:, i])[:, None]
            x, y = R[:, :, 0].copy(), R[:, :, 1].copy()          # R @ Rz(q): columns x, y turn by q
            R[:, :, 0], R[:, :, 1] = c * x + s * y, c * y - s * x
        between = post[:3, :3]
    R = fixed(R, between)
    return R, w, wd


def pilot_cues(model, dynamics, traj, point: str | None = None) -> Cues:
    """Specific force (g), angular velocity and acceleration at the head, in the head frame, along ``traj``."""
    pt = head_point(model, point)
    link = model.joint_index(pt.link)
    q, qd, qdd = (np.atleast_2d(np.asarray(x, dtype=float)) for x in (traj.q, traj.qd, traj.qdd))
    gravity = np.asarray(model.gravity, dtype=float)
    g0 = float(np.linalg.norm(gravity)) or STANDARD_GRAVITY
    f, w_h, wd_h = (np.empty((q.shape[0], 3)) for _ in range(3))
    for a in range(0, q.shape[0], CHUNK):       # in chunks: the (K, 3, 3) rotations of a long run stay small
        b = slice(a, a + CHUNK)
        _, _, acc = dynamics.point(pt.name, q[b], qd[b], qdd[b])
        R, w, wd = _link_frames(model, q[b], qd[b], qdd[b], link)
        Rt = np.swapaxes(R, 1, 2)
        f[b] = np.einsum("kij,kj->ki", Rt, np.asarray(acc) - gravity) / g0
        w_h[b], wd_h[b] = np.einsum("kij,kj->ki", Rt, w), np.einsum("kij,kj->ki", Rt, wd)
    return Cues(t=np.asarray(traj.t, dtype=float), specific_force=f, angular_velocity=w_h,
                angular_acceleration=wd_h, point=pt.name, link=pt.link)


def classify(cues: Cues, segments, thresholds: Thresholds | None = None) -> list[SegmentCue]:
    """Per segment ``(index, name, t_start, t_end, kind)``: the peaks of the cues within it and
    whether the canals (angular acceleration) and the otoliths (G-vector change) stay below
    the thresholds.  A segment holding no sample gets the sample nearest its start."""
    th = thresholds or Thresholds()
    t = cues.t
    wn = np.linalg.norm(cues.angular_velocity, axis=1)
    an = np.linalg.norm(cues.angular_acceleration, axis=1)
    g, onset = cues.g_level, np.abs(cues.onset_rate)
    tol = 1e-9 * max(1.0, float(abs(t[-1]))) if len(t) else 0.0
    out = []
    for seg in segments:
        index, name, t0, t1 = seg[0], seg[1], float(seg[2]), float(seg[3])
        inside = np.nonzero((t >= t0 - tol) & (t <= t1 + tol))[0]
        if inside.size == 0:
            inside = np.array([int(np.argmin(np.abs(t - t0)))])
        f = cues.specific_force[inside]
        change = float(np.max(np.linalg.norm(f - f[0], axis=1)))
        peak_a = float(an[inside].max())
        out.append(SegmentCue(index=index, name=str(name), t_start=t0, t_end=t1,
                              peak_angular_velocity=float(wn[inside].max()), peak_angular_acceleration=peak_a,
                              peak_g=float(g[inside].max()), peak_onset_rate=float(onset[inside].max()),
                              peak_force_change=change, rotation_sub=peak_a < th.angular_acceleration,
                              force_sub=change < th.specific_force_change))
    return out


def cues_csv(cues: Cues) -> str:
    """The cues as CSV, 12 significant digits: t [s], f_x, f_y, f_z, G [g], onset [g/s],
    w_x, w_y, w_z [rad/s], alpha_x, alpha_y, alpha_z [rad/s^2], head frame."""
    header = ["t", "f_x_g", "f_y_g", "f_z_g", "g_level", "onset_g_per_s", "w_x", "w_y", "w_z",
              "alpha_x", "alpha_y", "alpha_z"]
    data = np.column_stack([cues.t, cues.specific_force, cues.g_level, cues.onset_rate, cues.angular_velocity,
                            cues.angular_acceleration])
    buf = io.StringIO()
    np.savetxt(buf, data, fmt="%.12g", delimiter=",", header=",".join(header), comments="")
    return buf.getvalue()
