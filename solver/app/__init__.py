"""The command line (``cli``: ``python -m solver ...``) and the fluid-step benchmark (``bench``)."""
