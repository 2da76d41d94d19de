"""Immersed boundaries of rigid spheres on the lattice (see ``ibm.py``).

The package imports nothing eagerly: ``solver.ibm.radius_table`` (the calibration lookup that
case validation uses) and ``solver.ibm.settings`` load without the numba kernels; ``IBM`` and
``IBMError`` are loaded on first use."""

__all__ = ["IBM", "IBMError"]


def __getattr__(name):
    if name in __all__:
        from . import ibm

        return getattr(ibm, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
