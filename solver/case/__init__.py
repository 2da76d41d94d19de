"""The case and its units: the case schema and its validation (``schema``), the typed settings built
once from a validated case (``settings``), the conversion to lattice units (``units``, eq. 1 of the
seed) and the cost estimate of a case (``cost``)."""
