"""Immersed boundaries of rigid spheres on the lattice (see ``ibm.py``)."""
from .ibm import IBM, IBMError

__all__ = ["IBM", "IBMError"]
