"""Dynamical models: the Dubins car and the Mars entry vehicle."""

from .dubins import dubins_car

__all__ = ["dubins_car"]
