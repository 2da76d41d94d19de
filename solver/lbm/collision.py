"""Relaxation rates of the collision operator.

Two-relaxation-time (TRT) collision: the even (symmetric) part of the populations relaxes with
s+ = 1/tau+, which sets the viscosity nu = (tau+ - 1/2)/3; the odd part relaxes with s- = 1/tau-,
fixed by the magic parameter Lambda = (tau+ - 1/2)(tau- - 1/2). Lambda = 3/16 places a half-way
bounce-back wall exactly half-way between nodes whatever nu is, which is what the seed case at
nu ~ 1.6 needs. BGK is the special case s- = s+ (Lambda = (tau - 1/2)^2), kept for comparison.
"""
from dataclasses import dataclass

MAGIC_DEFAULT = 3.0 / 16.0
NU_RANGE = (1.0e-3, 5.0)
MODELS = ("trt", "bgk")


class CollisionError(ValueError):
    """A collision setting outside its valid range."""


@dataclass(frozen=True)
class Rates:
    """Relaxation rates (lattice units) of one collision setting."""

    model: str
    nu: float
    s_plus: float
    s_minus: float

    @property
    def magic(self):
        """Lambda = (1/s+ - 1/2)(1/s- - 1/2)."""
        return (1.0 / self.s_plus - 0.5) * (1.0 / self.s_minus - 0.5)


def rates(nu, model="trt", magic=MAGIC_DEFAULT):
    """Relaxation rates for kinematic viscosity ``nu`` (lattice units).

    Raises CollisionError naming the field and the allowed range when a rate would leave (0, 2),
    the range in which the linear collision is stable.
    """
    if model not in MODELS:
        raise CollisionError(f"collision: unknown model {model!r}; allowed: {', '.join(MODELS)}")
    lo, hi = NU_RANGE
    if not (lo <= nu <= hi):
        raise CollisionError(f"nu = {nu:.4g} lattice units is outside the allowed range [{lo}, {hi}]")
    tau_plus = 3.0 * nu + 0.5
    if model == "bgk":
        tau_minus = tau_plus
    else:
        if not (0.0 < magic <= 1.0):
            raise CollisionError(f"collision.magic = {magic} is outside the allowed range (0, 1]")
        tau_minus = 0.5 + magic / (tau_plus - 0.5)
    s_plus, s_minus = 1.0 / tau_plus, 1.0 / tau_minus
    for name, s in (("s_plus", s_plus), ("s_minus", s_minus)):
        if not (0.0 < s < 2.0):
            raise CollisionError(f"relaxation rate {name} = {s:.4g} is outside the stable range (0, 2)")
    return Rates(model, float(nu), s_plus, s_minus)
