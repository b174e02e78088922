"""The result of every funnel solver, and the error raised when a certificate fails."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional

import numpy as np
import pandas as pd

from ..ellipsoids import Ellipsoid
from ..trajectory import Trajectory

__all__ = ["Funnel", "CertificateError"]


class CertificateError(RuntimeError):
    """A solver could not certify a funnel step (infeasible, inaccurate, or failed its check).

    Attributes
    ----------
    knot : int or None
        The knot k at which the step k → k+1 failed.
    """

    def __init__(self, message, knot=None):
        super().__init__(message)
        self.knot = knot


def _package_version():
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("edlfunnel")
    except PackageNotFoundError:
        return "unknown"


@dataclass(frozen=True)
class Funnel:
    """A funnel: the levels ρ_k of the slices F_k = {x̄ : ½ x̄ᵀ P_k x̄ ≤ ρ_k}.

    Attributes
    ----------
    t : ndarray, shape (N,)
        Knot times.
    rho : ndarray, shape (N,)
        Levels ρ_k.
    P : ndarray, shape (N, n, n)
        Lyapunov shapes.
    reference : Trajectory
        The nominal trajectory the slices are centred on.
    method : str
        Which solver produced it (``"sampling_sos"``, ``"monte_carlo"``, ``"linear_ellipsoid"``).
    certified : bool
        True only when every step carries a checked certificate (SOS solvers). Monte Carlo
        and linear propagation are estimates, never certificates.
    diagnostics : pandas.DataFrame
        Per-knot solver data (one row per knot): samples, Gram size, residuals, status, time.
    options : dict
        The solver options used, including the seed.
    timing : dict
        Wall times in seconds (``"total"``, and solver-specific parts).
    trajectories : ndarray, shape (N, S, n), optional
        Monte Carlo sample trajectories (absolute states), when kept.
    version : str
        edlfunnel version that produced it.
    """

    t: np.ndarray
    rho: np.ndarray
    P: np.ndarray
    reference: Trajectory
    method: str
    certified: bool
    diagnostics: pd.DataFrame
    options: dict = field(default_factory=dict)
    timing: dict = field(default_factory=dict)
    trajectories: Optional[np.ndarray] = None
    version: str = field(default_factory=_package_version)

    def __post_init__(self):
        rho = np.asarray(self.rho, dtype=float)
        if rho.shape != (self.t.size,):
            raise ValueError(f"rho must have shape ({self.t.size},), got {rho.shape}")
        if not np.all(np.isfinite(rho)) or np.any(rho <= 0):
            raise ValueError("rho must be finite and positive at every knot")
        object.__setattr__(self, "rho", rho)

    @property
    def n_knots(self):
        """Number of knots N."""
        return self.t.size

    def slice(self, k):
        """The slice F_k as an Ellipsoid of absolute states, centred on x*_k."""
        return Ellipsoid(self.P[k] / self.rho[k], self.reference.x[k])

    def value(self, k, x):
        """V_k(x − x*_k) = ½ (x − x*_k)ᵀ P_k (x − x*_k) for absolute states x of shape (..., n)."""
        d = np.asarray(x, dtype=float) - self.reference.x[k]
        return 0.5 * np.einsum("...i,ij,...j->...", d, self.P[k], d)

    def contains(self, t_index, x, rtol=0.0):
        """Whether absolute states x (..., n) lie in the slice F_k, k = ``t_index``.

        Parameters
        ----------
        t_index : int
            Knot index k (0-based).
        x : ndarray, shape (..., n)
        rtol : float
            Relative slack on ρ_k.
        """
        if not -self.n_knots <= t_index < self.n_knots:
            raise IndexError(f"t_index {t_index} out of range for {self.n_knots} knots")
        return self.value(t_index, x) <= self.rho[t_index] * (1.0 + rtol)

    def to_frame(self):
        """One row per knot: time, ρ, slice volume, and the solver's diagnostics."""
        n = self.P.shape[1]
        sign, logdet = np.linalg.slogdet(self.P)
        frame = pd.DataFrame(
            {
                "knot": np.arange(self.n_knots),
                "t": self.t,
                "rho": self.rho,
                # log of vol(F_k) up to the constant unit-ball volume: (n/2) log(2ρ) − ½ log det P
                "log_volume": 0.5 * n * np.log(2.0 * self.rho) - 0.5 * logdet,
            }
        )
        if self.diagnostics is not None and len(self.diagnostics):
            extra = self.diagnostics.drop(columns=[c for c in ("knot", "t") if c in self.diagnostics])
            frame = pd.concat([frame, extra.reset_index(drop=True)], axis=1)
        return frame

    def plot(self, ax=None, **kwargs):
        """Plot ρ versus time; see :func:`edlfunnel.plotting.plot_rho`."""
        from ..plotting import plot_rho

        return plot_rho([self], ax=ax, **kwargs)
