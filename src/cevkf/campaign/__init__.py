"""Monte Carlo campaigns: many simulated shots through the estimators, on dask.distributed.

Modules, lowest first: :mod:`~cevkf.campaign.plan` (settings, per-run seeds and
randomised conditions), :mod:`~cevkf.campaign.shot_run` (one run: simulate,
estimate, score), :mod:`~cevkf.campaign.store` (manifest, run files, restart),
:mod:`~cevkf.campaign.summary` (the table and its aggregates),
:mod:`~cevkf.campaign.figures` and :mod:`~cevkf.campaign.report` (the products; the
page is assembled by :mod:`cevkf.report.page`), and :mod:`~cevkf.campaign.driver` (the
dask client). See ``docs/montecarlo.md``.
"""
