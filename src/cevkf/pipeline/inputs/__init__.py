"""What turns a shot into estimator inputs: the ambient conditions along the flight, the
telemetry frames grouped into instants, the IMU's held inputs, the rails of saturated
channels and the sequential estimators' sample stream. Used by every job, offline and
live.

Modules:

- ``ambient``
- ``frames``
- ``imu_inputs``
- ``rails``
- ``stream_build``
"""
