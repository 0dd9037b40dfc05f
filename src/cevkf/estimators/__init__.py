"""Estimators of Mach, angle of attack, sideslip and transducer calibration."""
