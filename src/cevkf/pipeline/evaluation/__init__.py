"""Scoring estimator runs against truth for the tools and campaigns, and the tap-layout
study.

Modules:

- ``scoring``
- ``layout_study``
"""
