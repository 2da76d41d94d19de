"""The settings of the immersed boundary: allowed values, defaults, and the error raised outside
them."""
from dataclasses import asdict, dataclass
import math

KERNELS = ("roma3", "peskin4")
KERNEL_WIDTH = {"roma3": 3, "peskin4": 4}
INNER = ("lattice", "rigid", "none")
#: the lowest density ratio rho_s / rho_f at which a case may take the rigid inner fluid
#: (Uhlmann 2005: that treatment goes unstable near 1.2)
RIGID_MIN_DENSITY_RATIO = 1.2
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


@dataclass(frozen=True)
class ForcingSettings:
    """The settings of the multi-direct forcing that a hydrodynamic-radius calibration depends on
    (``radius_table.settings_match``): delta kernel, passes per step, marker retraction, warm start."""

    kernel: str = KERNEL_DEFAULT
    n_iter: int = N_ITER_DEFAULT
    retraction: float = RETRACTION_DEFAULT
    warm_start: bool = True

    def __post_init__(self):
        """Each knob checked once, here (IBMError naming it and its allowed range)."""
        kernel_id(self.kernel)
        if isinstance(self.n_iter, bool) or int(self.n_iter) != self.n_iter or self.n_iter < 1:
            raise IBMError(f"ibm.n_iter = {self.n_iter!r} is outside the allowed range: integer >= 1")
        if not (math.isfinite(self.retraction) and self.retraction >= 0.0):
            raise IBMError(f"ibm.retraction = {self.retraction!r} is outside the allowed range [0, a_input)")
        object.__setattr__(self, "n_iter", int(self.n_iter))
        object.__setattr__(self, "retraction", float(self.retraction))
        object.__setattr__(self, "warm_start", bool(self.warm_start))

    def as_dict(self):
        return asdict(self)
