"""Analysis of recorded shots beyond the estimators: preprocessing, flow angles from the
IMU and radar (cevkf angles), aerodynamic coefficients (cevkf coefficients) and
transducer calibration records (cevkf calibrate).

Modules:

- ``preprocess``
- ``imu_angles``
- ``coefficients``
- ``coefficients_job``
- ``angles_job``
- ``calibrate``
"""
