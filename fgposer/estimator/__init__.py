"""The online estimator: calibration, per-frame measurements, and two backends (the paper's
per-frame solve and our fixed-lag window) that share every factor."""
