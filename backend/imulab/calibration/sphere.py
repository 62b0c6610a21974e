"""Nearly even directions on the unit sphere (a Fibonacci lattice): the cells of the
magnetometer's coverage gate and the probes of the gravity-coverage plot."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

Arr = NDArray[np.float64]


def fibonacci_sphere(n: int) -> Arr:
    """n nearly evenly spread unit vectors, shape (n, 3): also the centres of n nearly
    equal-area cells."""
    k = np.arange(n) + 0.5
    z = 1 - 2 * k / n
    phi = np.pi * (1 + 5**0.5) * k
    r = np.sqrt(1 - z**2)
    return np.column_stack([r * np.cos(phi), r * np.sin(phi), z])
