"""The vehicle's physics: one derivative, one function per physical effect.

Every quantity is laid out batch last (``zspuffin.core.rows``); one vehicle is a batch of one.
The stages, in the order the derivative (``derivative.py``) calls them:

==================  =====================================================================
``constants``       the vehicle's constants in the batched layout (made once per run)
``geometry``        strips and rotors at the wing angles (held per control step with ideal
                    servos, at the integrated angles with dynamic servos)
``immersion``       wetted fractions of strips, ellipsoids and hull cells; displaced volume
``hydrostatics``    gravity and buoyancy
``fuselage``        the fuselage's force coefficients (both media)
``hull_damping``    linear and quadratic water damping of the hull
``rigid_body``      rigid-body mass matrix, Coriolis terms, kinematics
``added_mass``      added mass of hull and strips: mass-matrix blocks, Kirchhoff/Munk terms
``strips``          the wing strips' section loads (the section model: one visible choice)
``rotors``          propellers, motors, ESCs and battery in the medium at each hub
``water_entry``     momentum taken by entering elements (von Karman)
``servos``          the wing servos' torque on the hinges
``derivative``      the sum of the above, and the mass-matrix solve
``vehicle``         the same derivative for one vehicle in the ``State`` pytree, and the
                    quantities of one state (immersion, added mass, energy, momentum, loads)
==================  =====================================================================
"""

from .derivative import HELD_SERVO_MODELS, derivative, hold, state_derivative  # noqa: F401
