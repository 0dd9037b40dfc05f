"""Aeroballistic shot simulator: 6-DOF free flight, sensors and telemetry."""
