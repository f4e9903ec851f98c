"""Actuator components: one physical model each, valid in air, in water and across the surface."""
