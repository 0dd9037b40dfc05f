"""Self-contained HTML reports of estimation results (``cevkf report``, ``docs/report.md``).

- :mod:`cevkf.report.results` reads result sets and run directories;
- :mod:`cevkf.report.shotdata` takes truth and the Mach sources from the shot;
- :mod:`cevkf.report.stats` computes errors, NEES, chi-square bounds, spectra;
- :mod:`cevkf.report.figures` draws the figures (matplotlib);
- :mod:`cevkf.report.page` assembles any page of sections (reusable: a campaign's
  summary is a list of :class:`~cevkf.report.page.Section` too);
- :mod:`cevkf.report.build` makes the sections of a shot's report.
"""
