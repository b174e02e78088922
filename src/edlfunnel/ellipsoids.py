"""Ellipsoids in the paper's convention, {x : ½ (x − c)ᵀ M (x − c) ≤ 1}.

The factor ½ matches the Lyapunov functions V(x̄) = ½ x̄ᵀ P x̄ of the funnel slices, so a
slice F_k = {V_k ≤ ρ_k} is ``Ellipsoid(P_k / rho_k)``. Every ellipsoid has a whitening
map x = c + L z, L = √2 C⁻ᵀ with M = C Cᵀ (Cholesky), that sends the unit sphere onto
its boundary; sampling, volumes and projections all go through it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ._checks import as_finite_array, as_generator, as_positive_definite

__all__ = ["Ellipsoid", "sample_unit_sphere"]


def sample_unit_sphere(count, dim, seed=None):
    """Uniform samples on the unit sphere S^{dim−1}, shape (count, dim)."""
    rng = as_generator(seed)
    z = rng.standard_normal((count, dim))
    return z / np.linalg.norm(z, axis=1, keepdims=True)


@dataclass(frozen=True)
class Ellipsoid:
    """The set {x : ½ (x − c)ᵀ M (x − c) ≤ 1}.

    Parameters
    ----------
    shape : ndarray, shape (n, n)
        Symmetric positive-definite M.
    center : ndarray, shape (n,), optional
        c, default the origin.

    Examples
    --------
    The unit disc is M = 2 I:

    >>> disc = Ellipsoid(2 * np.eye(2))
    >>> round(disc.volume(), 6) == round(np.pi, 6)
    True
    >>> disc.contains(np.array([[0.6, 0.6], [0.8, 0.7]])).tolist()
    [True, False]
    """

    shape: np.ndarray
    center: np.ndarray = None

    def __post_init__(self):
        shape = as_positive_definite(self.shape, "shape")
        n = shape.shape[0]
        center = np.zeros(n) if self.center is None else as_finite_array(self.center, "center", shape=(n,))
        for name, value in (("shape", shape), ("center", center)):
            value.setflags(write=False)
            object.__setattr__(self, name, value)

    @property
    def dim(self):
        """Dimension n."""
        return self.shape.shape[0]

    @property
    def whitening(self):
        """L (n, n) with x = c + L z mapping the unit sphere onto the boundary."""
        chol = np.linalg.cholesky(self.shape)
        return math.sqrt(2.0) * np.linalg.inv(chol).T

    def value(self, x):
        """½ (x − c)ᵀ M (x − c) for points of shape (..., n); ≤ 1 inside."""
        d = np.asarray(x, dtype=float) - self.center
        return 0.5 * np.einsum("...i,ij,...j->...", d, self.shape, d)

    def contains(self, x, rtol=0.0):
        """Whether points (..., n) lie in the set (with relative slack ``rtol``)."""
        return self.value(x) <= 1.0 + rtol

    def volume(self):
        """Lebesgue volume, (2π)^{n/2} / (Γ(n/2 + 1) √det M)."""
        n = self.dim
        return (2.0 * math.pi) ** (n / 2) / math.gamma(n / 2 + 1) / math.sqrt(np.linalg.det(self.shape))

    def sample_boundary(self, count, seed=None):
        """Points on the boundary, images of uniform points on the unit sphere, shape (count, n)."""
        return self.center + sample_unit_sphere(count, self.dim, seed) @ self.whitening.T

    def sample_interior(self, count, seed=None):
        """Points uniformly distributed in the volume, shape (count, n)."""
        rng = as_generator(seed)
        directions = sample_unit_sphere(count, self.dim, rng)
        radii = rng.random(count) ** (1.0 / self.dim)
        return self.center + (directions * radii[:, None]) @ self.whitening.T

    def scaled(self, level):
        """The sublevel set {½ (x − c)ᵀ M (x − c) ≤ level} as an Ellipsoid."""
        if not level > 0:
            raise ValueError(f"level must be positive, got {level}")
        return Ellipsoid(self.shape / level, self.center)

    def project(self, dims):
        """Orthogonal projection on the coordinates ``dims`` (the shadow of the set).

        The shadow of {½ xᵀ M x ≤ 1} on coordinates I is {½ yᵀ ((M⁻¹)_II)⁻¹ y ≤ 1}.
        """
        dims = list(dims)
        if len(set(dims)) != len(dims) or not all(0 <= d < self.dim for d in dims):
            raise ValueError(f"dims must be distinct indices below {self.dim}, got {dims}")
        inverse = np.linalg.inv(self.shape)
        return Ellipsoid(np.linalg.inv(inverse[np.ix_(dims, dims)]), self.center[dims])

    def outline(self, count=200):
        """Closed boundary curve of a 2-D ellipsoid, shape (count, 2), for plotting."""
        if self.dim != 2:
            raise ValueError(f"outline needs a 2-D ellipsoid (use project first), got dim {self.dim}")
        angle = np.linspace(0.0, 2.0 * math.pi, count)
        circle = np.stack([np.cos(angle), np.sin(angle)], axis=1)
        return self.center + circle @ self.whitening.T
