"""The settings of the immersed boundary: allowed values, defaults, and the error raised outside
them."""
import math

KERNELS = ("roma3", "peskin4")
KERNEL_WIDTH = {"roma3": 3, "peskin4": 4}
INNER = ("lattice", "none")
N_ITER_DEFAULT = 3
RETRACTION_DEFAULT = 0.3
KERNEL_DEFAULT = "roma3"
HALF_DIAG = 0.5 * math.sqrt(3.0)  # half the diagonal of a lattice cell


class IBMError(ValueError):
    """An immersed-boundary setting outside its allowed range."""


def kernel_id(kernel):
    """The number of a delta kernel in the kernels (0 roma3, 1 peskin4); IBMError if unknown."""
    if kernel not in KERNELS:
        raise IBMError(f"ibm.kernel = {kernel!r} is outside the allowed set: {' | '.join(KERNELS)}")
    return KERNELS.index(kernel)
