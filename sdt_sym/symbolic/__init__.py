"""Layer 2, the symbolic dynamics: SymPy kinematics and recursive Newton-Euler (eq. 1-4)."""
