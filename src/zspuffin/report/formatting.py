"""How a metric value is written in the results table (the terminal's and the HTML report's)."""

from __future__ import annotations


def fmt(v) -> str:
    """A metric value for the table."""
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, (int, float)):
        return f"{v:.4g}"
    return str(v)
