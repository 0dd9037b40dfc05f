"""The live path: the real-time estimator over a causal stream built as rows arrive (with
its causal IMU), replay of a recorded shot (cevkf replay), live reception (cevkf live)
and the estimate writer they stream through.

Modules:

- ``realtime``
- ``live_stream``
- ``causal_imu``
- ``live_job``
- ``replay_job``
- ``estimate_writer``
"""
