"""aggloforce: particle-resolved lattice-Boltzmann simulation of forces inside agglomerates."""
__version__ = "0.1.0"
