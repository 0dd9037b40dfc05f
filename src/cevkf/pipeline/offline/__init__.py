"""The recorded-shot estimation jobs: the batch method (cevkf batch), the filter and
smoother (cevkf smooth, cevkf run) and the internal consistency checks (cevkf check).

Modules:

- ``batch_job``
- ``smooth_job``
- ``checks``
"""
