"""Layer 6, reports: plots, the simulation report and the study report of any model."""
