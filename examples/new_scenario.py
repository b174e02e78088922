"""A new scenario in under 50 lines: a damped pendulum with a torque input and a torque disturbance.

Run from the repository root: ``PYTHONPATH=src python examples/new_scenario.py``.
"""

import numpy as np
import sympy as sp

import edlfunnel as ef

# 1. The system, from sympy: angle θ (rad), rate ω (rad/s); torque u (N m); unknown torque w (N m).
g, length, mass, damping = 9.81, 1.0, 1.0, 0.5  # m/s², m, kg, N m s/rad
theta, omega, u, w = sp.symbols("theta omega u w")
inertia = mass * length**2  # kg m²
dynamics = [omega, -g / length * sp.sin(theta) + (u + w - damping * omega) / inertia]
system = ef.System.from_sympy([theta, omega], [u], dynamics, disturbance=[w], name="damped pendulum")

# 2. A reference: the open-loop rollout (RK4 at the knots) from rest under a torque rising from 2 to 3.5 N m.
t = np.linspace(0.0, 2.0, 21)  # s
u_ref = (2.0 + 1.5 * t / t[-1])[:, None]  # N m
reference = ef.rollout(system, np.zeros(2), t, u_ref)

# 3. TVLQR about the reference: shapes P_k of V_k = ½ x̄ᵀ P_k x̄ and gains K_k.
P, K = ef.tvlqr(system, reference, Q=np.diag([10.0, 1.0]), R=np.eye(1), Qf=np.diag([10.0, 1.0]))

# 4. The sets, with the ½ of every ellipsoid: semi-axes a give M = diag(2 / a²).
initial_set = ef.Ellipsoid(np.diag(2.0 / np.array([0.2, 0.2]) ** 2))  # ±0.2 rad, ±0.2 rad/s
disturbance_set = ef.Ellipsoid(np.array([[2.0 / 0.5**2]]))  # |w| ≤ 0.5 N m
problem = ef.FunnelProblem(system, reference, P, K, initial_set, disturbance_set)

# 5. Certify, re-derive independently, and look for counterexamples of the exact closed-loop step.
funnel = ef.sampling_sos(problem, seed=0)
check = ef.verify(funnel)
search = ef.falsify(problem, funnel, condition="exact step", seed=0)

print(funnel.message)
print(f"certified: {funnel.certified} ({funnel.guarantee}); rho from {funnel.rho[0]:.4g} to {funnel.rho[-1]:.4g}")
print(f"verify success: {check.success}")
print(f"falsifier: largest margin {search.max_margin:.3g} (no violation found: {search.success})")
