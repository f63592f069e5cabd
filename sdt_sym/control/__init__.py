"""Layer 5, control: tuning, limits along a motion, the closed-loop runs and parameter studies."""
