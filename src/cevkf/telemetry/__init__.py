"""Live telemetry: the packet format, UDP sender and receiver, reordering, fault injection.

Nothing here estimates: packets in, table rows out (``cevkf.pipeline.live.live_stream``
turns rows into the sequential estimators' epochs). The packet format is in
``docs/telemetry.md``.
"""
