"""Jobs that join shots, estimators and output files, by use.

- :mod:`~cevkf.pipeline.inputs`: a shot turned into estimator inputs;
- :mod:`~cevkf.pipeline.models`: what every estimator job builds from a shot before it
  estimates (priors, the filter model, the static-error and model-error a priori);
- :mod:`~cevkf.pipeline.quality`: whether a result can be trusted (metrics, consistency,
  the radar check);
- :mod:`~cevkf.pipeline.offline`: ``cevkf batch``, ``smooth``, ``run``, ``check``;
- :mod:`~cevkf.pipeline.live`: ``cevkf replay`` and ``cevkf live``;
- :mod:`~cevkf.pipeline.recorded`: ``cevkf angles``, ``coefficients``, ``calibrate``;
- :mod:`~cevkf.pipeline.evaluation`: scoring for the tools and campaigns, the layout study.

Each layer imports only those listed after it (inputs last); offline, live and recorded
do not import one another (import-linter contract in pyproject.toml).
"""
