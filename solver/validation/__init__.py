"""The reference problems of the speed-against-error study: each runs one validation problem
with given knobs (resolution, time step, precision, forcing passes, lubrication) and returns what
it measured next to its reference value. ``runner.py`` times them and gathers one record per run;
``python -m solver validate PROBLEM --set KEY=VALUE ...`` runs one (the workflow's
``speed_vs_error`` target runs many)."""
