"""Sweeps: many simulated pilots over a grid of settings, and where each hypothesis holds.

``spec`` reads the sweep file; ``cells`` expands its grid into cells, each with its own derived protocol,
scene copies and operator population; ``backends`` runs participants on Dask distributed (or the local
process pool); ``runner`` drives a sweep through ``study.pilot`` (the same session code as ``pilot``);
``aggregate`` analyses each cell with ``analysis.pipeline`` and writes ``sweep.csv``, ``sweep.md`` and heat
maps. docs/sensitivity.md and docs/scaling.md describe them for a user.
"""
