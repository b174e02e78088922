"""Ready-made problems: the paper's Dubins car and Mars entry, and small teaching examples.

Each function returns a :class:`~edlfunnel.funnel.FunnelProblem` (or a
:class:`~edlfunnel.systems.System`) with every choice stated in its docstring, so the
chapters can quote it:

* :mod:`~edlfunnel.scenarios.dubins`: :func:`dubins`, the Dubins car of the paper's Figure 2;
* :mod:`~edlfunnel.scenarios.msl`: :func:`msl_entry` and :func:`msl_entry_funnel`, the
  Mars Science Laboratory entry of the paper's "Simulation Results", with its cached
  optimised reference (:mod:`~edlfunnel.scenarios.msl_reference`: :func:`load_msl_reference`,
  :func:`compute_msl_reference`) and its tables in physical units
  (:mod:`~edlfunnel.scenarios.msl_analysis`: :func:`entry_bounds`, :func:`entry_envelope`);
* :mod:`~edlfunnel.scenarios.examples`: :func:`van_der_pol`, :func:`random_linear`,
  :func:`drag_cart`, and :func:`chain`.

Nothing here imports matplotlib.
"""

from .dubins import dubins
from .examples import chain, drag_cart, random_linear, van_der_pol
from .msl import ENTRY_LIMITS, MSL_CERTIFIED_DENSITY, MSL_DISPERSIONS, msl_entry, msl_entry_funnel, parachute_goal
from .msl_analysis import (MSL_AS_FLOWN, ENTRY_QUANTITIES, entry_bounds, entry_envelope, entry_output_bounds,
                           msl_comparison_table)
from .msl_reference import MSLEntrySpec, compute_msl_reference, load_msl_reference, save_msl_reference

__all__ = [
    "dubins",
    "msl_entry",
    "msl_entry_funnel",
    "MSL_DISPERSIONS",
    "MSL_CERTIFIED_DENSITY",
    "compute_msl_reference",
    "load_msl_reference",
    "save_msl_reference",
    "msl_comparison_table",
    "ENTRY_LIMITS",
    "ENTRY_QUANTITIES",
    "entry_bounds",
    "entry_output_bounds",
    "entry_envelope",
    "parachute_goal",
    "MSLEntrySpec",
    "MSL_AS_FLOWN",
    "van_der_pol",
    "random_linear",
    "drag_cart",
    "chain",
]
