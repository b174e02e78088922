"""Dynamical models: the Dubins car and the Mars entry vehicle (Vinh's equations, MSL, atmosphere)."""

from . import atmosphere
from .atmosphere import (
    MARS_BIEXPONENTIAL,
    MARS_EXPONENTIAL,
    BiExponentialAtmosphere,
    ExponentialAtmosphere,
    fit_biexponential,
    glenn_mars_density,
)
from .dubins import dubins_car
from .entry import (
    EntryModel,
    EntryScaling,
    downrange_crossrange,
    entry_outputs,
    entry_profile,
    entry_state,
    entry_system,
    longitude_latitude,
    slice_footprint,
    validate_entry_state,
)
from .mars import MARS, Planet
from .msl import MSL, Vehicle

__all__ = [
    "dubins_car",
    "EntryModel",
    "EntryScaling",
    "entry_system",
    "entry_state",
    "entry_profile",
    "entry_outputs",
    "downrange_crossrange",
    "longitude_latitude",
    "slice_footprint",
    "validate_entry_state",
    *atmosphere.__all__,  # every atmosphere name is a model name
    "Planet",
    "MARS",
    "Vehicle",
    "MSL",
]
