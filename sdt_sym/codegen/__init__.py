"""Layer 3, the generator: CasADi functions and the C, headers and docs rendered from ``templates/``."""
from sdt_sym.version import require

require("gen", "sympy", "casadi", "jinja2", needed_for="the code generator")
