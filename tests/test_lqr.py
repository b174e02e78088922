import numpy as np
import pytest
import sympy as sp
from scipy.linalg import solve_continuous_are

from edlfunnel import System, Trajectory, tvlqr


def linear_system(A, B):
    n, m = B.shape
    x = sp.symbols(f"x0:{n}")
    u = sp.symbols(f"u0:{m}")
    rhs = sp.Matrix(A) * sp.Matrix(x) + sp.Matrix(B) * sp.Matrix(u)
    return System.from_sympy(x, u, list(rhs))


def test_tvlqr_converges_to_the_algebraic_riccati_solution(rng):
    n, m = 4, 2
    A = rng.standard_normal((n, n))
    B = rng.standard_normal((n, m))
    Q = np.diag(rng.uniform(0.5, 2.0, n))
    R = np.diag(rng.uniform(0.5, 2.0, m))
    system = linear_system(A, B)
    N = 801
    ref = Trajectory(np.linspace(0.0, 40.0, N), np.zeros((N, n)), np.zeros((N, m)))
    P, K = tvlqr(system, ref, Q, R, Q)
    P_are = solve_continuous_are(A, B, Q, R)
    np.testing.assert_allclose(P[0], P_are, rtol=1e-6, atol=1e-8)
    np.testing.assert_allclose(K[0], np.linalg.solve(R, B.T @ P_are), rtol=1e-6, atol=1e-8)
    np.testing.assert_allclose(P[-1], Q)


def test_tvlqr_rejects_bad_weights():
    system = linear_system(np.zeros((2, 2)), np.ones((2, 1)))
    ref = Trajectory(np.linspace(0, 1, 5), np.zeros((5, 2)), np.zeros((5, 1)))
    with pytest.raises(ValueError, match="R must be positive definite"):
        tvlqr(system, ref, np.eye(2), -np.eye(1), np.eye(2))
    with pytest.raises(ValueError, match="Q must be symmetric"):
        tvlqr(system, ref, np.array([[1.0, 2.0], [0.0, 1.0]]), np.eye(1), np.eye(2))
    with pytest.raises(ValueError, match="Qf must be 2x2"):
        tvlqr(system, ref, np.eye(2), np.eye(1), np.eye(3))
    with pytest.raises(ValueError, match="Q must be positive semidefinite"):
        tvlqr(system, ref, -np.eye(2), np.eye(1), np.eye(2))
