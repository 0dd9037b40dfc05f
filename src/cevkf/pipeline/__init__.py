"""Jobs that join shots, estimators and output files."""
