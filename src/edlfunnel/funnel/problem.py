"""The funnel problem: a system, a reference, Lyapunov shapes, gains and uncertainty sets."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Optional

import numpy as np

from .._checks import as_finite_array, as_positive_definite_stack, read_only
from ..ellipsoids import Ellipsoid
from ..systems import System
from ..trajectory import Trajectory

__all__ = ["FunnelProblem"]


@dataclass(frozen=True)
class FunnelProblem:
    """Everything a funnel solver needs.

    The funnel slices are F_k = {x̄ : V_k(x̄) = ½ x̄ᵀ P_k x̄ ≤ ρ_k}, x̄ = x − x*_k, for the
    closed loop u = u*_k − K_k x̄ (paper eq. funnel_discrete_slice).

    Parameters
    ----------
    system : System
        ẋ = f(x, u, w).
    reference : Trajectory
        The nominal (x*, u*) at N knots, dynamically consistent with ``system`` at w = 0.
    P : ndarray, shape (N, n, n)
        Symmetric positive-definite Lyapunov shapes (for instance from :func:`~edlfunnel.lqr.tvlqr`,
        but any are accepted).
    K : ndarray, shape (N, m, n)
        Feedback gains.
    initial_set : Ellipsoid
        S_1 = {x̄ : ½ x̄ᵀ M_1 x̄ ≤ 1}, a set of initial *deviations*, centred at 0.
    disturbance_set : Ellipsoid, optional
        W = {w : ½ wᵀ U w ≤ 1}, centred at 0; required exactly when the system has p > 0
        disturbances.

    Raises
    ------
    ValueError
        Naming the argument (and knot) that is inconsistent.
    """

    system: System
    reference: Trajectory
    P: np.ndarray
    K: np.ndarray
    initial_set: Ellipsoid
    disturbance_set: Optional[Ellipsoid] = None

    def __post_init__(self):
        if not isinstance(self.system, System):
            raise TypeError("system must be an edlfunnel System")
        if not isinstance(self.reference, Trajectory):
            raise TypeError("reference must be an edlfunnel Trajectory")
        n, m, N = self.system.n, self.system.m, self.reference.n_knots
        if (self.reference.n, self.reference.m) != (n, m):
            raise ValueError(
                f"reference has (n, m) = ({self.reference.n}, {self.reference.m}), system has ({n}, {m})"
            )
        P = as_positive_definite_stack(self.P, "P", N, n)
        K = as_finite_array(self.K, "K", shape=(N, m, n))
        _check_centred_ellipsoid(self.initial_set, "initial_set", n, "it is a set of deviations from x*_1")
        p = self.system.p
        if self.disturbance_set is None and p > 0:
            raise ValueError(f"the system has {p} disturbances: disturbance_set is required")
        if self.disturbance_set is not None:
            _check_centred_ellipsoid(self.disturbance_set, "disturbance_set", p, "w = 0 is nominal")
        for name, value in (("P", P), ("K", K)):
            object.__setattr__(self, name, read_only(value))

    @property
    def n_knots(self):
        """Number of knots N."""
        return self.reference.n_knots

    @property
    def t(self):
        """Knot times, shape (N,)."""
        return self.reference.t

    def initial_rho(self):
        """ρ_1 = λ_max(P_1, M_1), the smallest ρ with M_1 − P_1/ρ ⪰ 0 (paper eq. initial_constraint)."""
        from scipy.linalg import eigh

        return float(eigh(self.P[0], self.initial_set.matrix, eigvals_only=True)[-1])

    def segment(self, start=0, stop=None):
        """The same problem on the knots start … stop − 1 (a stretch of the reference).

        The sets, the system (with its compiled Taylor expansions) and the gains are shared;
        a forward funnel of the segment starts from ``initial_set`` at knot ``start``, a
        backward one ends in its goal at knot ``stop`` − 1.

        Parameters
        ----------
        start, stop : int
            Knot indices as in ``range(start, stop)`` (``stop`` default N; at least two knots).

        Returns
        -------
        FunnelProblem

        Examples
        --------
        >>> from edlfunnel.scenarios import dubins
        >>> dubins(n_knots=11).segment(6).n_knots
        5
        """
        stop = self.n_knots if stop is None else stop
        for name, value in (("start", start), ("stop", stop)):
            if isinstance(value, bool) or int(value) != value:
                raise ValueError(f"{name} must be an integer, got {value!r}")
        start, stop = int(start), int(stop)
        if not 0 <= start < stop <= self.n_knots or stop - start < 2:
            raise ValueError(f"need 0 <= start < stop <= {self.n_knots} and at least two knots, got "
                             f"start={start}, stop={stop}")
        ref = self.reference
        return dataclasses.replace(self, reference=Trajectory(ref.t[start:stop], ref.x[start:stop], ref.u[start:stop]),
                                   P=self.P[start:stop], K=self.K[start:stop])


def _check_centred_ellipsoid(value, name, dim, why_centred):
    """Raise unless ``value`` is an :class:`Ellipsoid` of dimension ``dim`` centred at 0.

    Parameters
    ----------
    value : object
        The argument to check.
    name : str
        Its name, for the messages.
    dim : int
        The dimension it must have.
    why_centred : str
        Why it must be centred at 0, for the message.

    Raises
    ------
    TypeError
        If ``value`` is not an Ellipsoid.
    ValueError
        If its dimension is not ``dim`` or its centre is not 0.
    """
    if not isinstance(value, Ellipsoid):
        raise TypeError(f"{name} must be an Ellipsoid")
    if value.dim != dim:
        raise ValueError(f"{name} must have dimension {dim}, got {value.dim}")
    if np.any(value.center != 0):
        raise ValueError(f"{name} must be centred at 0 ({why_centred})")
