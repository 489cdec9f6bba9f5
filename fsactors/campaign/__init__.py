"""Campaigns: many mission runs (missions × tracks × seeds × perception × parameters × faults)
as Ray work, one results table, a summary report and a comparison against a baseline.

``spec`` (the YAML file), ``expand`` (its runs), ``runner`` (the Ray work: per-run timeout,
failures, resume), ``results`` (CSV, JSON, HTML), ``baseline`` (regressions), ``command``
(``fsactors campaign``)."""
