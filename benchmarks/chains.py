"""Seeded random *generic* serial chains, written as model-file TOML text.

Generic means none of the structure a symbolic derivation can exploit: every twist
and joint offset is a uniform random angle away from any multiple of pi/2 (written
as a float with 17 significant digits, so the file reads back to the same double),
every link has a random length and d, a full inertia tensor at a random
orientation and a random centre of mass, and every joint an actuator.

    python -m benchmarks.chains 6 --seed 1 --convention modified   # print one
"""
from __future__ import annotations

import math

import numpy as np

__all__ = ["generic_chain_toml", "random_inertia"]

#: Angles closer than this (rad) to a multiple of pi/2 are drawn again.
_AWAY = 0.05


def _g(x: float) -> str:
    return f"{float(x):.17g}"


def _generic_angle(rng: np.random.Generator) -> float:
    while True:
        x = rng.uniform(-math.pi, math.pi)
        k = round(x / (math.pi / 2))
        if abs(x - k * math.pi / 2) > _AWAY:
            return x


def _rotation(rng: np.random.Generator) -> np.ndarray:
    """A uniformly random rotation (QR of a Gaussian matrix, signs fixed)."""
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q @ np.diag(np.sign(np.diag(r)))
    return q if np.linalg.det(q) > 0 else -q


def random_inertia(rng: np.random.Generator, mass: float) -> np.ndarray:
    """A full inertia tensor about the centre of mass that a real body could have.

    Built from a positive-definite second-moment matrix ``S = R diag(s) R^T`` of
    the mass distribution as ``I = tr(S) E - S``: then ``I_xx + I_yy - I_zz = 2 S_zz
    > 0`` in every frame, so the tensor is positive definite and satisfies the
    triangle inequality both for its diagonal and for its principal moments.
    """
    s = mass * rng.uniform(0.02, 0.2, 3) ** 2          # (radius of gyration)^2 * m, one per axis
    R = _rotation(rng)
    S = R @ np.diag(s) @ R.T
    return np.trace(S) * np.eye(3) - S


def generic_chain_toml(n: int, seed: int, convention: str = "standard", prismatic: float = 0.0) -> str:
    """Model-file text of a random generic chain of ``n`` joints.

    ``prismatic`` is the expected fraction of prismatic joints (0 by default, as the
    joint type is new): each joint is drawn prismatic with that probability and
    written as ``type = "prismatic"`` with a fixed ``theta`` and no ``offset``.
    The same ``(n, seed, convention, prismatic)`` always gives the same text.
    """
    if convention not in ("standard", "modified"):
        raise ValueError(f"convention must be 'standard' or 'modified', not {convention!r}")
    if not 0.0 <= prismatic <= 1.0:
        raise ValueError("prismatic is a fraction in [0, 1]")
    rng = np.random.default_rng([seed, n, 0 if convention == "standard" else 1])
    name = f"generic{n}_{convention[:3].replace('sta', 'std')}" + (f"_p{round(100 * prismatic)}" if prismatic else "")
    lines = [f"# Random generic {convention}-DH chain: n = {n}, seed = {seed}, prismatic fraction = {prismatic}.",
             "# Written by benchmarks/chains.py; twists and offsets are not multiples of pi/2.",
             f'name = "{name}"', f'title = "Generic {n}-joint chain, {convention} DH, seed {seed}"',
             f'convention = "{convention}"', "gravity = [0.0, 0.0, -9.81]", ""]
    for i in range(n):
        kind_prismatic = prismatic > 0 and rng.uniform() < prismatic
        alpha, offset = _generic_angle(rng), _generic_angle(rng)
        a, d = rng.uniform(0.05, 0.4), rng.uniform(0.05, 0.4) * rng.choice([-1.0, 1.0])
        mass = rng.uniform(0.5, 5.0)
        com = rng.uniform(-0.1, 0.1, 3)
        inertia = random_inertia(rng, mass)
        jm, ratio = rng.uniform(1e-5, 1e-3), rng.uniform(10.0, 160.0)
        lines += ["[[joint]]", f'name = "j{i + 1}"']
        if kind_prismatic:
            lines += ['type = "prismatic"', f"theta = {_g(offset)}"]
        lines += [f"a = {_g(a)}", f"alpha = {_g(alpha)}", f"d = {_g(d)}"]
        if not kind_prismatic:
            lines.append(f"offset = {_g(offset)}")
        (xx, xy, xz), (_, yy, yz), (_, _, zz) = inertia
        lines += ["[joint.link]", f"mass = {_g(mass)}", "com = [" + ", ".join(_g(x) for x in com) + "]",
                  f"inertia = {{ xx = {_g(xx)}, yy = {_g(yy)}, zz = {_g(zz)}, "
                  f"xy = {_g(xy)}, xz = {_g(xz)}, yz = {_g(yz)} }}",
                  "[joint.actuator]", f"rotor_inertia = {_g(jm)}", f"gear_ratio = {_g(ratio)}", ""]
    return "\n".join(lines)


if __name__ == "__main__":
    import argparse

    p = argparse.ArgumentParser(prog="python -m benchmarks.chains", description=__doc__.splitlines()[0])
    p.add_argument("n", type=int)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--convention", default="standard", choices=["standard", "modified"])
    p.add_argument("--prismatic", type=float, default=0.0)
    args = p.parse_args()
    print(generic_chain_toml(args.n, args.seed, args.convention, args.prismatic), end="")
