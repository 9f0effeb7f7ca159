"""Design sweeps (outlet width, tube arrangement), fits, and later calibration and diagnosis."""
