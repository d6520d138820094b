"""Countersink depth from the fitted radii (paper eqs. ``rm`` and ``z_csk``) and a perspective correction.

Geometry
--------
The camera looks along the hole axis from the standoff ``Z`` (optical centre to panel surface, mm).
The outer edge (radius ``R_m``) lies in the panel surface, at depth ``Z``; the inner edge (radius
``r_m``, where the cone of included angle ``phi`` meets the bore) lies deeper, at ``Z + Z'``, with
``Z'`` the countersink depth and ``t = tan(phi / 2)``:

.. math::

    R_m - r_m = Z' \\tan(\\phi/2).

Paper
    Both radii are scaled with the same ``Z/F``: ``r_m = r Z/F``, ``R_m = R Z/F``, so
    ``Z'_paper = (R - r) Z / (F t)``.

Perspective-corrected
    The inner edge is imaged from ``Z + Z'``: ``r_m = r (Z + Z') / F``. Substituting in the cone
    relation, ``Z' t = R Z/F - r (Z + Z')/F``, hence

    .. math::

        Z' = \\frac{(R - r) Z / F}{t + r / F}.

Bias of the paper's formula: ``Z'_paper - Z' = Z' (r/F) / t = Z' r_m / ((Z + Z') t)`` (exact), about
``r_m Z' / (Z t)``: the paper over-estimates the depth by the ratio of the inner radius to the
standoff, divided by ``tan(phi/2)``. For ``r_m = 2 mm``, ``Z = 90 mm``, ``Z' = 1 mm`` and
``phi = 100 deg`` that is 0.018 mm, comparable to the 0.025 mm precision the paper reports. It is a
bias, not noise, so repeatability studies do not reveal it.

Both models assume the hole axis is the optical axis. For a hole whose centre is ``X0`` mm off
axis the inner circle's image centre moves by about ``F X0 Z' / Z^2`` px towards the principal point
relative to the outer one (0.11 px at ``X0 = 1 mm``, 1.1 px at 10 mm, for F = 889 px, Z = 90 mm,
Z' = 1 mm), which is why the hole is measured when nearest the principal point.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


def radii_to_mm(r_px: float, R_px: float, focal_px: float, standoff_mm: float) -> tuple[float, float]:
    """Paper eq. ``rm``: ``(r_m, R_m) = (r, R) Z / F`` in mm.

    Parameters
    ----------
    r_px, R_px : float
        Inner and outer radius in the image, px.
    focal_px : float
        Focal length F, px.
    standoff_mm : float
        Distance Z from the optical centre to the panel surface, mm.
    """
    scale = standoff_mm / focal_px
    return r_px * scale, R_px * scale


def countersink_depth_mm(R_mm: float, r_mm: float, angle_deg: float) -> float:
    """Paper eq. ``z_csk``: ``Z' = (R_m - r_m) / tan(phi / 2)``.

    Parameters
    ----------
    R_mm, r_mm : float
        Outer and inner radius, mm (note the order, as in the paper's numerator).
    angle_deg : float
        Included countersink angle ``phi`` (e.g. 100 or 82 deg).
    """
    return (R_mm - r_mm) / math.tan(math.radians(angle_deg) / 2.0)


def countersink_depth_perspective_mm(
    r_px: float, R_px: float, focal_px: float, standoff_mm: float, angle_deg: float
) -> float:
    """Perspective-corrected depth ``Z' = (R - r) Z / F / (tan(phi/2) + r / F)``, mm (module docstring)."""
    t = math.tan(math.radians(angle_deg) / 2.0)
    return (R_px - r_px) * standoff_mm / focal_px / (t + r_px / focal_px)


def paper_depth_bias_mm(depth_mm: float, r_mm: float, standoff_mm: float, angle_deg: float) -> float:
    """Over-estimate ``Z'_paper - Z'`` of the paper's formula for a true depth and inner radius, mm.

    Exact: ``Z' r_m / ((Z + Z') tan(phi/2))``.
    """
    t = math.tan(math.radians(angle_deg) / 2.0)
    return depth_mm * r_mm / ((standoff_mm + depth_mm) * t)


def depth_sensitivity_mm_per_px(focal_px: float, standoff_mm: float, angle_deg: float) -> float:
    """``dZ'/dR_px`` of the paper's formula: depth change per pixel of radius error, mm/px."""
    return standoff_mm / (focal_px * math.tan(math.radians(angle_deg) / 2.0))


@dataclass(frozen=True)
class DepthEstimate:
    """Depth of one countersink from its fitted radii.

    Attributes
    ----------
    depth_mm : float
        Countersink depth ``Z'`` (perspective-corrected if ``perspective``, else the paper's).
    r_mm, R_mm : float
        Inner and outer radius in mm consistent with ``depth_mm`` (inner scaled with ``Z + Z'``
        when perspective-corrected).
    depth_paper_mm : float
        The paper's uncorrected estimate, for comparison.
    perspective : bool
        Whether the correction was applied.
    """

    depth_mm: float
    r_mm: float
    R_mm: float
    depth_paper_mm: float
    perspective: bool


def estimate_depth(
    r_px: float,
    R_px: float,
    *,
    focal_px: float,
    standoff_mm: float,
    angle_deg: float,
    perspective: bool = True,
) -> DepthEstimate:
    """Depth and metric radii of a countersink from fitted radii in px.

    Parameters
    ----------
    r_px, R_px : float
        Fitted inner and outer radius, px.
    focal_px : float
        Focal length, px.
    standoff_mm : float
        Optical centre to panel surface, mm.
    angle_deg : float
        Included countersink angle, degrees.
    perspective : bool
        Apply the perspective correction (default) or return the paper's estimate.
    """
    r_mm_paper, R_mm = radii_to_mm(r_px, R_px, focal_px, standoff_mm)
    z_paper = countersink_depth_mm(R_mm, r_mm_paper, angle_deg)
    if not perspective:
        return DepthEstimate(z_paper, r_mm_paper, R_mm, z_paper, False)
    z = countersink_depth_perspective_mm(r_px, R_px, focal_px, standoff_mm, angle_deg)
    r_mm = r_px * (standoff_mm + z) / focal_px
    return DepthEstimate(z, r_mm, R_mm, z_paper, True)
