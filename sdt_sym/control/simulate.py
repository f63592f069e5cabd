"""The standard input of the generated software-in-the-loop program (``<name>_sil``)."""
from __future__ import annotations

import numpy as np

from sdt_sym.model.options import Feedforward

__all__ = ["sil_stdin"]


def sil_stdin(traj, kp, kd, feedforward: Feedforward, substeps: int = 1, print_rows: bool = True,
              rows: int | None = None) -> str:
    """The standard input of the generated ``<name>_sil`` program (see its header):
    gains, switches, then one reference row ``t q qd qdd`` per period, exact decimals."""
    feedforward = Feedforward.parse(feedforward)
    head = (f"kp {' '.join(map(repr, map(float, kp)))}\nkd {' '.join(map(repr, map(float, kd)))}\n"
            f"ff {feedforward.value} substeps {int(substeps)} print {int(print_rows)}\n")
    data = np.column_stack([traj.t, traj.q, traj.qd, traj.qdd])[:rows]
    return head + "\n".join(" ".join(map(repr, r)) for r in data.tolist()) + "\n"
