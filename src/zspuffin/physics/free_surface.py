"""Foils near the free surface: the image of each wetted strip's flow in the surface.

``[free_surface] model`` names the surface's limit (``FreeSurface``; its table is the thin plate's
solution, ``vehicle.surface_images``, tabulated in ``vehicles/surface_images.csv``):

* ``"none"`` (default): every wetted strip has its deep-water circulation and added mass;
* ``"phi0"``: the surface as phi = 0 (high Froude number U / sqrt(g c) and high frequency
  omega^2 c / g): the image vortex of the same sign lowers the strip's incidence; circulation and
  added mass fall with depth/chord h/c, each to half of its deep value at the surface (0.62 and
  0.68 of it at h/c = 0.1, 0.85 and 0.91 at 0.5);
* ``"rigid"``: the surface as a rigid lid (low Froude number and frequency): the image of the
  opposite sign raises both, as in ground effect (2.5 and 2.0 times at h/c = 0.1, 1.19 and 1.10
  at 0.5; held at their h/c = 0.05 values, 4.2 and 3.1, nearer the surface).

On the strips (h: the strip's mid-chord depth under the local surface, waves included), the
section model's three-quarter-chord upwash is multiplied by 1 - f w (1 - chi_circulation), and
the wetted share that scales the strip's added mass becomes f (1 - w (1 - chi_mass)), with its
rate for the entry momentum (a strip gains added mass as it goes deeper); f is the wetted share
and w = |n . e_z| the strip's alignment with the surface (1 parallel to it, the theory's case; 0
normal to it: a named shortcut, the image of an inclined plate is not computed).

The two limits bracket the real surface. At the flapping tests' conditions (U^2 / (g c) of about
0.1, U / sqrt(g h) of about 0.6-1 at 10-16 mm depth, omega^2 c / g of about 1-2) the surface's own
waves take part and neither limit holds: between them the circulation of a strip a tenth of a
chord deep lies anywhere from 0.6 to 2.5 times its deep value, which is why the default is the
deep value (inside the bracket) and the predictions' sensitivity to the two limits is reported
(docs/model.md). Ventilation of surface-piercing strips is not modelled.
"""

from __future__ import annotations

import jax.numpy as jnp

from ..core.types import FREE_SURFACE_MODELS, FreeSurface  # noqa: F401  (the choices of [free_surface] model)


def image_factors(fs: FreeSurface, x):
    """(chi_circulation, chi_mass, d chi_mass / dx) at depth/chord x (above the surface, x < 0,
    as at x = 0), interpolated in the table."""
    x = jnp.maximum(x, 0.0)
    return (jnp.interp(x, fs.depth_chord, fs.circulation), jnp.interp(x, fs.depth_chord, fs.added_mass),
            jnp.where(x > 0.0, jnp.interp(x, fs.depth_chord, fs.added_mass_slope), 0.0))


def strip_factors(fs: FreeSurface, chord, depth, alignment, fraction, fraction_density):
    """(circulation factor, added-mass share, its derivative with respect to the surface height)
    of strips (S, B) at ``depth`` m under the surface (mid-chord), of ``chord`` (S, 1), with
    ``alignment`` |n . e_z| and wetted share ``fraction`` (d/d(surface height): ``fraction_density``)."""
    if fs.model == "none":  # static
        return 1.0, fraction, fraction_density
    chi_c, chi_m, slope = image_factors(fs, depth / chord)
    m = 1.0 - alignment * (1.0 - chi_m)
    return (1.0 - fraction * alignment * (1.0 - chi_c), fraction * m,
            fraction_density * m + fraction * alignment * slope / chord)
