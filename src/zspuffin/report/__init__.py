"""Figures and reports (matplotlib); nothing in the physics imports this package."""
