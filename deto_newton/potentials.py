"""Bond potentials U(δ) with force F = dU/dδ and stiffness k = d²U/dδ².

δ = r − r0 (mm, tension positive); k0 in kN/mm, a in 1/mm; U in kN·mm, F in kN.
Every method is vectorised over δ and safe for any finite δ: no cancellation
for small |aδ|, and +inf energy (never NaN, never a RuntimeWarning) where an
exponential would overflow.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

_SERIES_EDGE = 1e-2  # below this |x|, e^x − 1 − x is summed as a series


def _as_float_array(delta) -> np.ndarray:
    return np.asarray(delta, dtype=float)


def _exp_minus_one_minus_x(x: np.ndarray) -> np.ndarray:
    """e^x − 1 − x without cancellation; +inf where e^x overflows."""
    small = np.abs(x) < _SERIES_EDGE
    xs = np.where(small, x, 0.0)
    series = xs * xs * (0.5 + xs * (1 / 6 + xs * (1 / 24 + xs * (1 / 120 + xs / 720))))
    with np.errstate(over="ignore"):
        direct = np.expm1(x) - x
    return np.where(small, series, direct)


def _log_cosh(x: np.ndarray) -> np.ndarray:
    """ln cosh x = |x| + ln(1 − m/2) with m = 1 − e^{−2|x|}; a series below |x| = 0.01."""
    ax = np.abs(x)
    m = -np.expm1(-2.0 * ax)
    far = ax + np.log1p(-0.5 * m)
    x2 = np.minimum(ax, _SERIES_EDGE) ** 2
    series = x2 * (0.5 - x2 * (1 / 12 - x2 / 45))
    return np.where(ax < _SERIES_EDGE, series, far)


def _sech_squared(x: np.ndarray) -> np.ndarray:
    e = np.exp(-2.0 * np.abs(x))
    return 4.0 * e / (1.0 + e) ** 2


@dataclass(frozen=True)
class Potential:
    """Base class: a pair potential with stiffness k0 (kN/mm) and nonlinearity a (1/mm)."""

    k0: float = 100.0
    a: float = 400.0
    name: ClassVar[str] = ""
    description: ClassVar[str] = ""

    def energy(self, delta) -> np.ndarray:
        raise NotImplementedError

    def force(self, delta) -> np.ndarray:
        raise NotImplementedError

    def stiffness(self, delta) -> np.ndarray:
        raise NotImplementedError

    @property
    def is_linear(self) -> bool:
        return False


@dataclass(frozen=True)
class Linear(Potential):
    name: ClassVar[str] = "lin"
    description: ClassVar[str] = "linear elastic, U = k0 δ²/2"

    def energy(self, delta):
        d = _as_float_array(delta)
        with np.errstate(over="ignore"):
            return 0.5 * self.k0 * d * d

    def force(self, delta):
        return self.k0 * _as_float_array(delta)

    def stiffness(self, delta):
        return np.full_like(_as_float_array(delta), self.k0)

    @property
    def is_linear(self) -> bool:
        return True


@dataclass(frozen=True)
class Weak(Potential):
    name: ClassVar[str] = "weak"
    description: ClassVar[str] = "strain-hardening both ways, F = (k0/a) tanh(aδ)"

    def energy(self, delta):
        x = self.a * _as_float_array(delta)
        return self.k0 / self.a**2 * _log_cosh(x)

    def force(self, delta):
        return self.k0 / self.a * np.tanh(self.a * _as_float_array(delta))

    def stiffness(self, delta):
        return self.k0 * _sech_squared(self.a * _as_float_array(delta))


@dataclass(frozen=True)
class WeakTension(Potential):
    name: ClassVar[str] = "weak_t"
    description: ClassVar[str] = "hardening in tension, stiffening in compression, F = (k0/a)(1 − e^{−aδ})"

    def energy(self, delta):
        x = self.a * _as_float_array(delta)
        return self.k0 / self.a**2 * _exp_minus_one_minus_x(-x)

    def force(self, delta):
        x = self.a * _as_float_array(delta)
        with np.errstate(over="ignore"):
            return -self.k0 / self.a * np.expm1(-x)

    def stiffness(self, delta):
        x = self.a * _as_float_array(delta)
        with np.errstate(over="ignore"):
            return self.k0 * np.exp(-x)


@dataclass(frozen=True)
class WeakCompression(Potential):
    name: ClassVar[str] = "weak_c"
    description: ClassVar[str] = "stiffening in tension, hardening in compression, F = (k0/a)(e^{aδ} − 1)"

    def energy(self, delta):
        x = self.a * _as_float_array(delta)
        return self.k0 / self.a**2 * _exp_minus_one_minus_x(x)

    def force(self, delta):
        x = self.a * _as_float_array(delta)
        with np.errstate(over="ignore"):
            return self.k0 / self.a * np.expm1(x)

    def stiffness(self, delta):
        x = self.a * _as_float_array(delta)
        with np.errstate(over="ignore"):
            return self.k0 * np.exp(x)


@dataclass(frozen=True)
class Stiff(Potential):
    name: ClassVar[str] = "stiff"
    description: ClassVar[str] = "stiffening both ways, F = (k0/a) sinh(aδ)"

    def energy(self, delta):
        x = self.a * _as_float_array(delta)
        with np.errstate(over="ignore"):
            return self.k0 / self.a**2 * 2.0 * np.sinh(0.5 * x) ** 2

    def force(self, delta):
        x = self.a * _as_float_array(delta)
        with np.errstate(over="ignore"):
            return self.k0 / self.a * np.sinh(x)

    def stiffness(self, delta):
        x = self.a * _as_float_array(delta)
        with np.errstate(over="ignore"):
            return self.k0 * np.cosh(x)


POTENTIALS: dict[str, type[Potential]] = {
    cls.name: cls for cls in (Linear, Weak, WeakTension, WeakCompression, Stiff)
}


def potential_names() -> list[str]:
    """Names accepted by :func:`get_potential`."""
    return list(POTENTIALS)


def get_potential(name: str, k0: float = 100.0, a: float = 400.0) -> Potential:
    """The potential called ``name`` with stiffness k0 (kN/mm) and nonlinearity a (1/mm)."""
    if name not in POTENTIALS:
        raise ValueError(f"potential {name!r} is unknown; allowed: {', '.join(POTENTIALS)}")
    for field, value in (("k0", k0), ("a", a)):
        if not (np.isfinite(value) and value > 0):
            raise ValueError(f"potential parameter {field} = {value!r} must be a positive finite number")
    return POTENTIALS[name](k0=float(k0), a=float(a))
