"""Layer 2, the symbolic dynamics: SymPy kinematics and recursive Newton-Euler (eq. 1-4)."""
from sdt_sym.version import require

require("gen", "sympy", needed_for="deriving the dynamics")
