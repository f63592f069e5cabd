"""The published numbers of the paper "Control system design of spatial disorientation
trainer", each with where the paper gives it, and the test of whether a model is the
machine those numbers describe.

Nothing below the paper layer imports this module: the generic library computes,
and the paper layer compares what it computed with these values.

Which model is "the SDT with the paper's data"
----------------------------------------------
:func:`is_paper_machine` decides by the data the paper publishes about the machine,
not by the model's name: the four joints in order (planetary arm, yaw, roll,
pitch), their actuators (rotor inertia, gear ratio, rated torque, Section 4) and
the lowest natural frequency omega_r (Section 4).  The paper does not publish link
geometry or mass properties, so those are left free.  A file hash of the bundled
``sdt.toml`` would be stricter but wrong for the paper's own procedure:
``sdt-gen calibrate`` must recognise a copy of the SDT whose masses are not yet
fitted (that is what it fits them for), and a comment or layout edit would drop the
comparison.  A model named ``sdt`` with other actuators is not the paper's machine,
and a renamed copy with the paper's actuators is.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["ACTUATORS", "NOMINAL_SDT", "OMEGA_R", "RUNS", "TABLE1", "TITLE", "PaperRun", "is_paper_machine",
           "table1_by_joint"]

TITLE = "Control system design of spatial disorientation trainer"

#: Lowest natural frequency of the structure [rad/s]; Section 4: 10.5028 Hz from the CAD model.
OMEGA_R = 65.99

#: Section 4, the drives: joint -> (rotor inertia J_m [kg m^2], gear ratio r, rated torque [N m]).
#: Planetary: AC motor, 37 N m at 3000 rpm, J_m = 291e-4 kg m^2, gearbox 67.2:1; yaw: torque
#: motor, 2380 N m, J_m = 173e-2 kg m^2; roll and pitch: torque motors, 1350 N m, J_m = 53.1e-2 kg m^2.
ACTUATORS = {
    "planetary": (291e-4, 67.2, 37.0),
    "yaw": (1.73, 1.0, 2380.0),
    "roll": (0.531, 1.0, 1350.0),
    "pitch": (0.531, 1.0, 1350.0),
}

#: Table 1: per joint 1..4, J_eff,max [kg m^2], variation of J_eff along the typical motion
#: [%], K_P and K_D as printed (eqs. 7 and 8 with omega_r above).
TABLE1 = (
    {"jeff_max": 3.62, "variation": 43.56, "kp": 3.95e3, "kd": 239.4},
    {"jeff_max": 2704.8, "variation": 18.51, "kp": 2.94e6, "kd": 1.79e5},
    {"jeff_max": 796.35, "variation": 7.3, "kp": 8.67e5, "kd": 5.3e4},
    {"jeff_max": 251.56, "variation": 26.12, "kp": 2.74e5, "kd": 1.66e4},
)


@dataclass(frozen=True)
class PaperRun:
    """One of the paper's closed-loop runs: its figure, disturbance and finding in words."""

    figure: str
    A: float            # relative load-torque error amplitude, T_L = T^_L (1 + A sin(omega_D t))
    omega_d: float      # rad/s
    says: str           # the paper's finding; its figures are plots without numbers


#: The runs of Figs. 7, 8 and 9 (PD against computed torque), keyed by the bundled
#: scenario that reproduces each; A and omega_D as the paper states them with each figure.
RUNS = {
    "nominal": PaperRun("Fig. 7", 0.05, 100.0, "errors of computed torque insignificantly differ from PD; in "
                                                "some segments they are slightly larger"),
    "vel_x20": PaperRun("Fig. 8", 0.125, 100.0, "errors of computed torque are significantly smaller"),
    "acc_x50": PaperRun("Fig. 9", 0.125, 100.0, "computed torque is compared with PD (the conclusion: significant "
                                                 "improvement at higher speeds)"),
}

#: Not the paper's: the project's nominal SDT design that ``sdt-gen calibrate`` stays
#: close to (the paper does not publish mass properties).  Masses [kg] and principal
#: moments about the COM [kg m^2] in each link's frame: an arm with counterweight of
#: about 3 t and 3 m radius; a yaw ring, a roll ring and a cabin with seat, displays
#: and pilot, of the size the paper's torque motors (2380 and 1350 N m) are chosen for.
NOMINAL_SDT = {
    "planetary": {"mass": 3000.0, "xx": 600.0, "yy": 5200.0, "zz": 5500.0},
    "yaw": {"mass": 700.0, "xx": 700.0, "yy": 1300.0, "zz": 700.0},
    "roll": {"mass": 450.0, "xx": 350.0, "yy": 500.0, "zz": 300.0},
    "pitch": {"mass": 420.0, "xx": 220.0, "yy": 190.0, "zz": 250.0},
}


def _same(a: float | None, b: float) -> bool:
    return a is not None and math.isclose(a, b, rel_tol=1e-9, abs_tol=0.0)


def is_paper_machine(model) -> bool:
    """True when ``model`` carries the paper's published machine data (module docstring):
    the joints planetary, yaw, roll, pitch in that order, their Section 4 actuators and
    omega_r.  The name, geometry and mass properties do not count."""
    if tuple(model.joint_names) != tuple(ACTUATORS) or not _same(model.lowest_natural_frequency, OMEGA_R):
        return False
    return all(_same(j.actuator.rotor_inertia, jm) and _same(j.actuator.gear_ratio, r)
               and _same(j.actuator.rated_torque, tau)
               for j, (jm, r, tau) in zip(model.joints, ACTUATORS.values()))


def table1_by_joint(model) -> dict[str, dict[str, float]]:
    """Table 1's row of every joint of the paper's machine, variation as a fraction; {} otherwise."""
    if not is_paper_machine(model):
        return {}
    return {name: dict(row, variation=row["variation"] / 100) for name, row in zip(model.joint_names, TABLE1)}
