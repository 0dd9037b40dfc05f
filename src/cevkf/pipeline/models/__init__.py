"""What every estimator job builds from a shot before it estimates: the priors (prior file,
transducer calibration, radar Mach), the sequential estimators' filter model, and the a
priori of the transducers' static error and of the pressure model's error. Shared by the
offline jobs and the live filter.

Modules:

- ``priors``
- ``filter_setup``
- ``static_error``
- ``model_error``
- ``model_average``
- ``quantisation``
"""
