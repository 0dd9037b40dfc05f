"""Whether a result can be trusted: the metrics against truth, the consistency statistics
every job reports and warns on, and the check of an estimate's Mach against the radar's.
Used by every job.

Modules:

- ``metrics``
- ``consistency``
- ``radar_check``
"""
