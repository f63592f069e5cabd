"""The VEX-encoded clones of the largest scalar functions (``sdt_sym.codegen.emit.vex_clones``).

* on the SDT with every function of ``<name>_casadi.c`` cloned (``render(...,
  vex_instructions=0)``): a C program calls each entry point on 300 seeded states and
  writes the outputs' bytes; built as it is (the clone runs on a processor with AVX) and
  with ``SDT_SYM_PORTABLE_SCALAR`` (the portable code only), the two write the same bytes,
  and only the first holds the clones' code;
* the same file compiled to assembly in GNU C mode with contraction allowed
  (``-ffp-contract=fast``) holds VEX arithmetic and no fused multiply-add, while a clone
  whose target allows FMA does hold one (so the check can fail);
* (slow) a generic 7-DoF chain at the default thresholds: its inverse-dynamics derivatives
  are cloned, its forward-dynamics derivatives are the joint-lane kernel with VEX code of its
  own (``sdt_sym.codegen.joint_lanes``), and again the outputs are the portable code's to the bit.
"""
from __future__ import annotations

import json
import re
import subprocess
from pathlib import Path

import numpy as np
import pytest

from sdt_sym.codegen.emit import COLD_FUNCTIONS, VEX_INSTRUCTION_LIMIT, VEX_INSTRUCTIONS, VEX_TARGET, render, write_output
from sdt_sym.runtime.build import C_FLAGS, compile_c, dynamics_sources
from helpers import FMA, chain_model, needs_cc

pytestmark = [needs_cc, pytest.mark.cc]

#: The inputs the harness fills, by name: seeded uniform ranges (rad, rad/s, rad/s^2, N m).
RANGES = {"q": 3.2, "qd": 2.0, "qdd": 5.0, "tau": 5.0, "tau_m": 0.5}


def avx() -> bool:
    try:
        return any(line.startswith("flags") and " avx " in f"{line} " for line in Path("/proc/cpuinfo").read_text().splitlines())
    except OSError:
        return False


def harness(gen: Path, name: str, states: int, seed: int) -> tuple[str, list[str]]:
    """A C program writing, for each function of ``<name>_casadi.c`` in turn, every output of
    every one of ``states`` seeded states as raw doubles on stdout; and the keys in order."""
    manifest = json.loads((gen / "manifest.json").read_text())
    rng = np.random.default_rng(seed)
    n = manifest["dof"]
    lines = ["#include <stdio.h>", f'#include "{name}_dynamics.h"']
    for k, r in RANGES.items():
        x = rng.uniform(-r, r, states * n)
        lines.append(f"static const double X_{k}[{x.size}] = {{" + ", ".join(repr(float(v)) for v in x) + "};")
    lines += ["static double out[4096];", "int main(void) {", "  int s;"]
    keys = []
    for key, f in manifest["functions"].items():
        if key in COLD_FUNCTIONS or key.startswith("point_") or not set(f["inputs"]) <= set(RANGES):
            continue
        size = sum(int(np.prod(v)) for v in f["outputs"].values())
        assert size <= 4096
        at, outs = 0, []
        for shape in f["outputs"].values():
            outs.append(f"out + {at}")
            at += int(np.prod(shape))
        args = [f"X_{k} + s * {n}" for k in f["inputs"]] + outs
        lines += [f"  for (s = 0; s < {states}; ++s) {{",
                  f"    if ({name}_{key}({', '.join(args)}) != 0) return 1;",
                  f"    fwrite(out, sizeof(double), {size}, stdout);", "  }"]
        keys.append(key)
    lines += ["  return 0;", "}", ""]
    return "\n".join(lines), keys


def build(gen: Path, name: str, tmp: Path, tag: str, flags: list[str], states: int = 300) -> tuple[Path, set[str]]:
    """The harness built with ``flags`` (without the lane kernels, which it does not call and
    which take most of the compile time), and the clones its ``<name>_casadi.c`` holds."""
    src, keys = harness(gen, name, states, 5)
    assert len(keys) >= 4
    (tmp / f"vex_{tag}.c").write_text(src)
    flags = C_FLAGS + [f"-I{gen}", "-DSDT_SYM_SCALAR_BATCH"] + flags
    obj = tmp / f"casadi_{tag}.o"
    subprocess.run(["cc", *flags, "-c", str(gen / f"{name}_casadi.c"), "-o", str(obj)], check=True)
    nm = subprocess.run(["nm", str(obj)], capture_output=True, text=True, check=True).stdout
    clones = {w.split(".")[0] for w in nm.split() if re.search(r"_vex(\.|$)", w)}
    others = [s for s in dynamics_sources(gen, name) if not str(s).endswith("_casadi.c")]
    exe = compile_c([tmp / f"vex_{tag}.c", *others], tmp / f"vex_{tag}", flags=flags, extra=[str(obj)])
    return exe, clones


def outputs(exe: Path) -> bytes:
    data = subprocess.run([str(exe)], capture_output=True, check=True).stdout
    assert len(data) > 0 and np.all(np.isfinite(np.frombuffer(data, dtype=np.float64)))
    return data


@pytest.fixture(scope="module")
def sdt_cloned(tmp_path_factory):
    """The SDT's generated folder with every function of ``sdt_casadi.c`` cloned."""
    out = tmp_path_factory.mktemp("vex") / "sdt"
    write_output(render("sdt", vex_instructions=0), out)
    return out


def test_clones_give_the_portable_results_to_the_bit(sdt_cloned, tmp_path):
    if not avx():
        pytest.skip("the processor has no AVX: the clones would not run")
    header = (sdt_cloned / "sdt_dynamics.h").read_text()
    assert header.count("(VEX clone) */") >= 10
    portable, none = build(sdt_cloned, "sdt", tmp_path, "portable", ["-DSDT_SYM_PORTABLE_SCALAR"])
    dispatched, clones = build(sdt_cloned, "sdt", tmp_path, "dispatched", [])
    assert len(clones) >= 10 and none == set()       # only the dispatched build holds the clones
    assert outputs(dispatched) == outputs(portable)


def test_clones_have_no_fused_multiply_add(sdt_cloned, tmp_path):
    """GNU C mode allows contraction (``-ffp-contract=fast``): the clones' target has no FMA,
    so their assembly still has none; a target with FMA would."""
    src = sdt_cloned / "sdt_casadi.c"

    def asm(path: Path) -> str:
        """The assembly of the clones alone."""
        s = tmp_path / (path.stem + ".s")
        subprocess.run(["cc", "-std=gnu99", "-O3", "-ffp-contract=fast", "-DSDT_SYM_SCALAR_BATCH", "-S", str(path), "-o",
                        str(s)], check=True)
        bodies = re.findall(r"^(casadi_f\d+_vex[.\w]*):\n(.*?)^\t\.size\t\1,", s.read_text(), re.M | re.S)
        assert len(bodies) >= 10
        return "\n".join(b for _, b in bodies)

    text = asm(src)
    assert re.search(r"\bvmulsd\b", text) and re.search(r"\bvaddsd\b", text)
    assert FMA.search(text) is None, FMA.search(text).group(0)
    fma = tmp_path / "sdt_casadi_fma.c"
    fma.write_text(src.read_text().replace(VEX_TARGET, '__attribute__((target("avx,fma")))'))
    assert FMA.search(asm(fma)) is not None


@pytest.mark.slow
def test_generic_chain_derivatives_are_cloned_or_kernels_and_equal(tmp_path):
    model = chain_model(7, 1, "standard")
    gen = tmp_path / model.name
    write_output(render(model), gen)
    header = (gen / f"{model.name}_dynamics.h").read_text()
    cloned = set(re.findall(rf"\(VEX clone\) \*/\nint {model.name}_(\w+)\(", header))
    kernels = set(re.findall(rf"\(joint-lane kernel\) \*/\nint {model.name}_(\w+)\(", header))
    manifest = json.loads((gen / "manifest.json").read_text())
    # the forward dynamics' derivatives are the joint-lane kernel (sdt_sym.codegen.joint_lanes), with VEX code
    # of its own, and the other large functions are cloned
    assert kernels == {k for k, f in manifest["functions"].items() if f["form"].startswith("joint lanes")}
    assert kernels == {"forward_dynamics_derivatives", "motor_forward_dynamics_derivatives"}
    big = {k for k, f in manifest["functions"].items()
           if k not in set(COLD_FUNCTIONS) | kernels and VEX_INSTRUCTIONS <= f["instructions"] <= VEX_INSTRUCTION_LIMIT}
    assert "inverse_dynamics_derivatives" in big
    assert cloned == big
    if avx():
        dispatched, clones = build(gen, model.name, tmp_path, "dispatched", [], 100)
        portable, none = build(gen, model.name, tmp_path, "portable", ["-DSDT_SYM_PORTABLE_SCALAR"], 100)
        # one clone per cloned function, and the kernel's VEX code; the portable build has neither
        assert len(clones) == len(big) + 1 and "Joint_lanes_vex" in clones and none == set()
        assert outputs(dispatched) == outputs(portable)
