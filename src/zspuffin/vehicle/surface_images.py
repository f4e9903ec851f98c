"""A thin flat plate under a free surface, in its two limits: its circulation and its added mass
against its depth, by a discrete-vortex solution (numpy). ``tools/generate_surface_images.py``
tabulates it into ``vehicles/surface_images.csv``, which ``physics.free_surface`` interpolates.

The surface condition is met by images, the mirror point 2h above each vortex at depth h:

* ``"phi0"``, the surface as phi = 0: the limit of high Froude number U / sqrt(g c) and of high
  frequency omega^2 c / g (Faltinsen, Hydrodynamics of High-Speed Marine Vehicles, 2005, ch. 6;
  the "biplane image" of hydrofoil theory). The image vortex has the same sign (its potential,
  the vortex angle, cancels on the surface); its upwash lowers the plate's incidence, and the
  circulation and the added mass fall, each to half of its deep value at the surface;
* ``"rigid"``, the surface as a rigid lid (no normal velocity): the limit of low Froude number
  and frequency. The image has the opposite sign, as in ground effect; both loads grow without
  bound as the plate nears the surface.

Circulation (steady, incidence alpha, Kutta condition): N lumped vortices at the panels'
quarter points, the normal velocity cancelled at their three-quarter points (exact for one flat
plate in unbounded flow: Gamma = pi c U alpha, C_L = 2 pi alpha). Added mass (heave, no
circulation): N constant-strength doublet panels (a vortex pair at each panel's edges), the
normal velocity V met at the panel centres; m = rho sum(mu) dx / V, deep pi rho c^2 / 4 per unit
span (within 0.3 % at N = 800). Far from the surface both follow the images' far field,
1 -+ (c/h)^2 / 16 and 1 -+ (c/h)^2 / 32 (tests/test_free_surface.py). Linear theory: a plate
parallel to the surface, small incidence and motion; the surface's waves are left out.
"""

from __future__ import annotations

import numpy as np

SURFACES = {"phi0": 1.0, "rigid": -1.0}  # the image's sign


def _upwash(dx, dy):
    """Normal (vertical) velocity at offset (dx, dy) from a unit counterclockwise point vortex."""
    return dx / (2.0 * np.pi * (dx * dx + dy * dy))


def circulation_ratio(depth_chord: float, surface: str = "phi0", panels: int = 400) -> float:
    """Circulation of a plate at depth/chord ``depth_chord`` under the surface over its deep value."""
    x_v = (np.arange(panels) + 0.25) / panels
    x_c = (np.arange(panels) + 0.75) / panels
    dx = x_c[:, None] - x_v[None, :]
    deep = np.linalg.solve(_upwash(dx, 0.0), -np.ones(panels)).sum()
    near = np.linalg.solve(_upwash(dx, 0.0) + SURFACES[surface] * _upwash(dx, 2.0 * depth_chord), -np.ones(panels))
    return float(near.sum() / deep)


def added_mass_per_chord2(depth_chord: float | None, surface: str = "phi0", panels: int = 800) -> float:
    """Heave added mass per unit span / (rho c^2) at depth/chord ``depth_chord`` (None: deep, pi / 4)."""
    edges = np.linspace(0.0, 1.0, panels + 1)
    x_c = 0.5 * (edges[1:] + edges[:-1])
    pair = lambda dy: _upwash(x_c[:, None] - edges[None, :-1], dy) - _upwash(x_c[:, None] - edges[None, 1:], dy)
    a = pair(0.0) if depth_chord is None else pair(0.0) + SURFACES[surface] * pair(2.0 * depth_chord)
    return float(abs(np.linalg.solve(a, np.ones(panels)).sum()) / panels)


def added_mass_ratio(depth_chord: float, surface: str = "phi0", panels: int = 800) -> float:
    """Heave added mass of a plate at depth/chord ``depth_chord`` under the surface over its deep value."""
    return added_mass_per_chord2(depth_chord, surface, panels) / added_mass_per_chord2(None, surface, panels)
