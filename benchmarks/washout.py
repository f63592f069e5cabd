"""The classical washout of every bundled flight: perception score, limits and closed loop.

    python -m benchmarks.washout         # writes benchmarks/washout_results.md

Per bundled flight (docs/flight-format.md): the flight's peak G and the SDT's, per channel the share of
the flight's time the SDT's perception is within the detection threshold of the flight's
(``sdt_sym.control.cueing.score``), the limits and ratings the trajectory passes (``check_trajectory``),
the nonlinear closed loop (``closed_loop``: its status, the least torque margin and the worst tracking
error), the onset gain the washout's limiter kept, and the wall time of the washout.
"""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from sdt_sym import load_model
from sdt_sym.control.cueing import check_trajectory, closed_loop, cue, flight_perception, score, sdt_perception
from sdt_sym.control.generated import dynamics_for
from sdt_sym.model.flight import bundled_flights, load_flight

HERE = Path(__file__).resolve().parent
KEYS = ("perceived_roll_rate", "perceived_pitch_rate", "perceived_yaw_rate", "perceived_roll", "perceived_pitch",
        "Gx", "Gy", "Gz")


def main() -> int:
    model = load_model("sdt")
    dyn = dynamics_for(model)
    rows = ["| flight | peak G flight | peak G SDT | " + " | ".join(f"within {k} [%]" for k in KEYS)
            + " | limits passed | closed loop | least torque margin [%] | max abs e [mrad] | onset gain | washout [s] |",
            "|" + "---|" * (len(KEYS) + 9)]
    for name in bundled_flights():
        fl = load_flight(name)
        t0 = time.perf_counter()
        res = cue(model, dyn, fl, "washout")
        took = time.perf_counter() - t0
        sc = {c.key: c for c in score(flight_perception(fl), sdt_perception(model, dyn, res.traj)).channels}
        loop = closed_loop(model, dyn, res.traj)
        k = int(np.argmin(loop.torque_margin))
        gain = res.notes[1].split("onset gain ")[1].split()[0] if "onset gain" in res.notes[1] else "1"
        rows.append(f"| `{name}` | {np.linalg.norm(fl.f_H, axis=1).max():.3f} | {res.traj.g_level.max():.3f} | "
                    + " | ".join(f"{100 * sc[key].within:.0f}" for key in KEYS)
                    + f" | {len(check_trajectory(model, dyn, res.traj))} | {loop.status} | "
                    f"{100 * loop.torque_margin[k]:.1f} ({model.joint_names[k]}) | {1e3 * max(loop.max_error):.4f} | "
                    f"{gain} | {took:.1f} |")
        print(rows[-1], flush=True)
    text = ("# Classical washout of the bundled flights\n\n`python -m benchmarks.washout` (the machine may have been "
            "loaded: the wall times are indicative).\n\n" + "\n".join(rows) + "\n")
    from sdt_sym.files import atomic_write

    atomic_write(HERE / "washout_results.md", text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
