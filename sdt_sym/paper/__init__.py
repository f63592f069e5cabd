"""Layer 7, the paper's study of the SDT: its published numbers, calibration and comparisons."""
