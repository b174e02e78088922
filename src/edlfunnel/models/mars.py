"""Physical constants of Mars used by the entry model.

All values are SI. Each constant carries its source; change them through
:func:`dataclasses.replace` on :data:`MARS`, never by editing attributes.

References
----------
Vinh1980, SuttonGraves1971, Way2013.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["Planet", "MARS", "EARTH_STANDARD_GRAVITY"]

#: Standard gravity used to express sensed deceleration in Earth g (CGPM 1901), m/s².
EARTH_STANDARD_GRAVITY = 9.80665


@dataclass(frozen=True)
class Planet:
    """A spherical, uniformly rotating planet with a point-mass gravity field.

    Parameters
    ----------
    name : str
        Name used in labels.
    radius : float
        Reference (equatorial) radius R, m. Altitude is ``r - radius``.
    mu : float
        Gravitational parameter μ, m³/s².
    rotation_rate : float
        Sidereal rotation rate Ω, rad/s.
    sutton_graves_k : float
        Sutton–Graves stagnation-point constant k in SI units
        (q in W/m² = k √(ρ / r_n) V³ with ρ in kg/m³, r_n in m, V in m/s).

    Examples
    --------
    >>> round(MARS.surface_gravity, 3)
    3.713
    """

    name: str
    radius: float
    mu: float
    rotation_rate: float
    sutton_graves_k: float

    @property
    def surface_gravity(self):
        """μ / R², m/s²."""
        return self.mu / self.radius**2


#: Mars. R = 3396.2 km (IAU 2009 equatorial radius), μ = 42 828.37 km³/s² (JPL planetary
#: constants), Ω = 7.088 24e-5 rad/s (sidereal day 24.6229 h). These are the values of
#: the edlfunnel issue and of MSL entry studies. Sutton–Graves k = 1.9027e-4 SI for a
#: CO₂/N₂ Mars atmosphere (Sutton & Graves 1971, Table; the usual value in Mars EDL
#: analyses).
MARS = Planet(
    name="Mars",
    radius=3396.2e3,
    mu=42828.37e9,
    rotation_rate=7.08824e-5,
    sutton_graves_k=1.9027e-4,
)
