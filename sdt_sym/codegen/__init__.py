"""Layer 3, the generator: CasADi functions and the C, headers and docs rendered from ``templates/``."""
