"""The light's intensity profile: one definition for the twin's robots, the
synthetic camera, the projector and the tracker's spot fit.

With ``q`` the squared distance from the spot centre over the squared radius:
``flat`` is 1 inside the radius, ``cone`` falls linearly to 0 at the radius,
``gaussian`` is ``exp(-2 q)`` (the radius is the 1/e² radius). Each is 1 at the
centre; multiply by the light's intensity.
"""
from __future__ import annotations

import numpy as np

PROFILES = ("flat", "gaussian", "cone")

# Beyond this many radii a profile is below 1/200 of its peak.
REACH = {"flat": 1.0, "cone": 1.0, "gaussian": 1.63}


def profile_q(kind: str, q):
    """Relative intensity from the squared normalised distance q = (d / r)²."""
    q = np.asarray(q)
    if kind == "flat":
        return (q <= 1.0).astype(q.dtype if q.dtype.kind == "f" else float)
    if kind == "gaussian":
        return np.exp(q * q.dtype.type(-2.0)) if q.dtype.kind == "f" else np.exp(-2.0 * q)
    if kind == "cone":
        return np.maximum(1.0 - np.sqrt(q), 0.0).astype(q.dtype if q.dtype.kind == "f" else float)
    raise ValueError(f"unknown light profile {kind!r}; expected one of {', '.join(PROFILES)}")


def profile(kind: str, d, radius: float):
    """Relative intensity at distances ``d`` from the spot centre."""
    d = np.asarray(d, dtype=float)
    if radius <= 0.0:
        return np.zeros_like(d)
    return profile_q(kind, (d / radius) ** 2)
