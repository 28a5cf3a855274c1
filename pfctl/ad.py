"""Forward-mode automatic differentiation with dual numbers, vectorized over numpy arrays.

Why our own: ``phi_dot`` must be the exact total derivative of ``r_d`` along the measured
motion (docs/theory.md sec. 4). The expression is a few dozen elementary operations;
a dual number gives it exactly and cheaply inside the right-hand side, vectorized over
scenarios, without a heavy AD framework. Only the operations the guidance law uses exist.
The functions below accept plain floats/arrays too, so one law serves both.
"""

from __future__ import annotations

import numpy as np


class Dual:
    """``a + b eps`` with ``eps^2 = 0``: value ``a`` and directional derivative ``b``."""

    __slots__ = ("val", "der")
    __array_priority__ = 100

    def __init__(self, val, der):
        self.val = val
        self.der = der

    def __add__(self, o):
        if isinstance(o, Dual):
            return Dual(self.val + o.val, self.der + o.der)
        return Dual(self.val + o, self.der)

    __radd__ = __add__

    def __sub__(self, o):
        if isinstance(o, Dual):
            return Dual(self.val - o.val, self.der - o.der)
        return Dual(self.val - o, self.der)

    def __rsub__(self, o):
        return Dual(o - self.val, -self.der)

    def __neg__(self):
        return Dual(-self.val, -self.der)

    def __mul__(self, o):
        if isinstance(o, Dual):
            return Dual(self.val * o.val, self.der * o.val + self.val * o.der)
        return Dual(self.val * o, self.der * o)

    __rmul__ = __mul__

    def __truediv__(self, o):
        if isinstance(o, Dual):
            return Dual(self.val / o.val, (self.der * o.val - self.val * o.der) / o.val**2)
        return Dual(self.val / o, self.der / o)

    def __rtruediv__(self, o):
        return Dual(o / self.val, -o * self.der / self.val**2)

    def __pow__(self, n):
        return Dual(self.val**n, n * self.val ** (n - 1) * self.der)


def value(x):
    return x.val if isinstance(x, Dual) else x


def sin(x):
    if isinstance(x, Dual):
        return Dual(np.sin(x.val), np.cos(x.val) * x.der)
    return np.sin(x)


def cos(x):
    if isinstance(x, Dual):
        return Dual(np.cos(x.val), -np.sin(x.val) * x.der)
    return np.cos(x)


def arcsin(x):
    if isinstance(x, Dual):
        return Dual(np.arcsin(x.val), x.der / np.sqrt(1.0 - x.val**2))
    return np.arcsin(x)


def sqrt(x):
    if isinstance(x, Dual):
        r = np.sqrt(x.val)
        return Dual(r, 0.5 * x.der / r)
    return np.sqrt(x)


def absolute(x):
    if isinstance(x, Dual):
        return Dual(np.abs(x.val), np.sign(x.val) * x.der)
    return np.abs(x)


def sinc(x):
    """Unnormalized ``sin(x)/x`` with its derivative, exact through ``x = 0``."""
    v = value(x)
    small = np.abs(v) < 1e-4
    safe = np.where(small, 1.0, v)
    f = np.where(small, 1.0 - v * v / 6.0, np.sin(safe) / safe)
    if not isinstance(x, Dual):
        return f
    df = np.where(small, -v / 3.0 + v**3 / 30.0,
                  (safe * np.cos(safe) - np.sin(safe)) / safe**2)
    return Dual(f, df * x.der)
