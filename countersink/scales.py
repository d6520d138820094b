"""Image scales of the inspection from the optics, the standoff and the hole sizes in mm.

Nothing in the inspection core is a pixel constant that fits one lens. The quantities that set the
detector's and the fitter's scales are physical: the hole sizes and spacing on the part (mm), the
standoff ``Z`` (mm), the focal length ``F`` (px, i.e. lens focal length over pixel pitch), the flow
speed ``|u| = F |v| / Z`` (px/s) and the sensor's timestamp jitter (s). This module converts them, in
one place, into the pixel values the array functions of :mod:`countersink.detection`,
:mod:`countersink.tracking` and :mod:`countersink.fitting` take. Each derivation is written next to
its value in :func:`pixel_scales`; ``docs/scales.md`` collects them with a worked example.

Which hole sizes: the workpiece's CAD where it is known (:meth:`HoleSizes.from_workpiece`), else the
sweep file's ``hole_sizes_mm`` (:meth:`HoleSizes.from_dict`), else :data:`DEFAULT_HOLE_SIZES`, the
envelope of the shipped part family (workpieces A, B and C). A part outside that envelope needs its
range given; the scales then follow it on any lens and standoff.

The per-pixel terms (the width of a warped edge) are in pixels on purpose: they are set by the pixel
grid, the point-spread function and the timestamp jitter times the flow, none of which scales with the
magnification.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from countersink.camera import ConfigError


def diameter_tolerance_ok(lower_mm: float, upper_mm: float) -> bool:
    """Whether ``(lower, upper)`` are a drawing's limits on a diameter about its nominal, mm: finite,
    ``lower <= 0 <= upper`` and ``upper > lower``. The one rule of the workpiece file
    (:meth:`countersink.workpiece.Hole.validate`) and of the sizes as they come over the bus (:class:`CountersinkSize`).
    """
    return math.isfinite(lower_mm) and math.isfinite(upper_mm) and lower_mm <= 0.0 <= upper_mm and upper_mm > lower_mm


@dataclass(frozen=True)
class CountersinkSize:
    """One countersink size of the part's drawing: nominal bore, rim, angle and their tolerances, mm and deg.

    The pair gate of the two-edge fit (:func:`countersink.measure.pair_gate`) bounds a measured pair by it: a
    countersink of this size has its bore radius ``r`` and its rim width ``R - r = Z' tan(phi/2)`` within
    the ranges below, whatever the camera.

    Attributes
    ----------
    through_radius_mm : float
        Nominal bore radius ``r`` (the drawing's through diameter / 2).
    outer_radius_mm : float
        Nominal radius ``R`` at the panel surface.
    angle_deg : float
        Nominal included angle ``phi``.
    depth_tolerance_mm : float
        Half-width ``t`` of the drawing's depth tolerance (``Z' +- t``).
    angle_tolerance_deg : float
        Half-width ``a`` of the angle's tolerance (``phi +- a``); the uncertainty budget's default where the
        drawing states none (:data:`countersink.uncertainty.DEFAULT_ANGLE_TOLERANCE_DEG`).
    through_diameter_tolerance_mm : (float, float) or None
        The drawing's limits ``(lower, upper)`` on the through diameter, mm on the diameter (``lower <= 0 <=
        upper``; the workpiece's ``through_diameter_tolerance_mm``): a bore drilled anywhere in them conforms, so
        the pair gate admits it (:meth:`bore_radius_offsets_mm`). None (not stated): the nominal bore alone.
    """

    through_radius_mm: float
    outer_radius_mm: float
    angle_deg: float
    depth_tolerance_mm: float
    angle_tolerance_deg: float
    through_diameter_tolerance_mm: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        bt = self.through_diameter_tolerance_mm
        if bt is not None:  # from JSON (config_json on the bus): a list of two numbers
            try:
                lo, hi = (float(v) for v in bt)
            except (TypeError, ValueError):
                raise ValueError(
                    f"hole_sizes.countersinks: through_diameter_tolerance_mm must be (lower, upper) mm, got {bt!r}"
                ) from None
            if not diameter_tolerance_ok(lo, hi):
                raise ValueError(
                    "hole_sizes.countersinks: through_diameter_tolerance_mm must satisfy lower <= 0 <= upper, "
                    f"upper > lower (mm), got {bt!r}"
                )
            object.__setattr__(self, "through_diameter_tolerance_mm", (lo, hi))
        for name in ("through_radius_mm", "outer_radius_mm", "depth_tolerance_mm", "angle_tolerance_deg"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"hole_sizes.countersinks: {name} must be a positive number, got {v}")
        if not self.outer_radius_mm > self.through_radius_mm:
            raise ValueError(
                f"hole_sizes.countersinks: outer_radius_mm ({self.outer_radius_mm}) must exceed through_radius_mm "
                f"({self.through_radius_mm})"
            )
        if not 0 < self.angle_deg - self.angle_tolerance_deg and self.angle_deg + self.angle_tolerance_deg < 180:
            raise ValueError(
                f"hole_sizes.countersinks: angle {self.angle_deg} +- {self.angle_tolerance_deg} deg must lie in "
                "(0, 180) deg"
            )

    @property
    def depth_mm(self) -> float:
        """Nominal depth ``Z' = (R - r) / tan(phi/2)``, mm."""
        return (self.outer_radius_mm - self.through_radius_mm) / math.tan(math.radians(self.angle_deg) / 2)

    def bore_radius_offsets_mm(self) -> tuple[float, float]:
        """The drawing's limits on the bore radius about ``through_radius_mm``, ``(lower, upper)``, mm.

        Half the diameter's tolerance (a radius moves by half the diameter's change); ``(0.0, 0.0)`` where the
        drawing states none, so the gate's bound ``lower - m_r <= r_m - r_n <= upper + m_r`` is then exactly
        today's ``|r_m - r_n| <= m_r`` (adding or subtracting 0.0 is exact).
        """
        if self.through_diameter_tolerance_mm is None:
            return (0.0, 0.0)
        lo, hi = self.through_diameter_tolerance_mm
        return (0.5 * lo, 0.5 * hi)

    def rim_width_range_mm(self) -> tuple[float, float]:
        """Smallest and largest rim width ``R - r`` a countersink within the drawing's tolerances has, mm.

        ``R - r = Z' tan(phi/2)`` with ``Z'`` in ``Z'_nom +- t`` and ``phi`` in ``phi_nom +- a`` (both limits
        together: the extreme parts the tolerances allow).
        """
        lo = max(self.depth_mm - self.depth_tolerance_mm, 0.0)
        hi = self.depth_mm + self.depth_tolerance_mm
        a = self.angle_tolerance_deg
        return (
            lo * math.tan(math.radians(self.angle_deg - a) / 2),
            hi * math.tan(math.radians(self.angle_deg + a) / 2),
        )


@dataclass(frozen=True)
class HoleSizes:
    """The range of hole geometry an inspection should expect, on the part, in mm.

    Attributes
    ----------
    max_outer_radius_mm : float
        Largest radius at the panel surface (a countersink's ``R``, or a plain hole's bore radius).
    min_inner_radius_mm : float
        Smallest bore radius ``r``.
    min_spacing_mm : float
        Closest centre-to-centre distance of two holes.
    max_depth_mm : float
        Deepest countersink ``Z'`` (sets the parallax between the two edges off the axis).
    countersinks : tuple of CountersinkSize
        Every countersink size of the part's drawing with its tolerances (:meth:`from_workpiece`): what the
        pair gate bounds a measured pair by. Empty (a sweep file's ``hole_sizes_mm`` states only the envelope):
        the gate is off.
    """

    max_outer_radius_mm: float
    min_inner_radius_mm: float
    min_spacing_mm: float
    max_depth_mm: float
    countersinks: tuple[CountersinkSize, ...] = ()

    def __post_init__(self) -> None:
        try:  # from JSON (config_json on the bus): a list of mappings
            sizes = tuple(s if isinstance(s, CountersinkSize) else CountersinkSize(**s) for s in self.countersinks)
        except TypeError as exc:
            raise ValueError(f"hole_sizes.countersinks: expected CountersinkSize mappings ({exc})") from None
        object.__setattr__(self, "countersinks", sizes)
        for name in ("max_outer_radius_mm", "min_inner_radius_mm", "min_spacing_mm"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"hole_sizes: {name} must be a positive number of mm, got {v}")
        if not (math.isfinite(self.max_depth_mm) and self.max_depth_mm >= 0):
            raise ValueError(f"hole_sizes: max_depth_mm must be >= 0 mm, got {self.max_depth_mm}")
        if self.min_inner_radius_mm > self.max_outer_radius_mm:
            raise ValueError(
                f"hole_sizes: min_inner_radius_mm ({self.min_inner_radius_mm}) exceeds max_outer_radius_mm "
                f"({self.max_outer_radius_mm})"
            )

    @classmethod
    def from_workpiece(cls, workpiece) -> HoleSizes:
        """The envelope of one part's CAD holes (:class:`countersink.workpiece.Workpiece`)."""
        holes = list(workpiece.holes)
        if not holes:
            raise ValueError(f"workpiece {workpiece.name!r} has no holes")
        xy = np.array([[h.x_mm, h.y_mm] for h in holes], dtype=np.float64)
        if len(holes) > 1:
            d = np.hypot(xy[:, None, 0] - xy[None, :, 0], xy[:, None, 1] - xy[None, :, 1])
            d[np.diag_indices_from(d)] = np.inf
            spacing = float(d.min())
        else:  # one hole: nothing to separate it from; the spacing bound is its own diameter
            spacing = 4.0 * max(h.outer_radius_mm for h in holes)
        from countersink.uncertainty import DEFAULT_ANGLE_TOLERANCE_DEG

        sizes = {
            CountersinkSize(
                through_radius_mm=h.inner_radius_mm,
                outer_radius_mm=h.outer_radius_mm,
                angle_deg=float(h.countersink_angle_deg),
                depth_tolerance_mm=float(h.depth_tolerance_mm),
                angle_tolerance_deg=float(
                    DEFAULT_ANGLE_TOLERANCE_DEG
                    if h.countersink_angle_tolerance_deg is None
                    else h.countersink_angle_tolerance_deg
                ),
                through_diameter_tolerance_mm=h.through_diameter_tolerance_mm,
            )
            for h in holes
            if h.is_countersunk
        }
        return cls(
            max_outer_radius_mm=max(h.outer_radius_mm for h in holes),
            min_inner_radius_mm=min(h.inner_radius_mm for h in holes),
            min_spacing_mm=spacing,
            max_depth_mm=max(h.depth_mm for h in holes),
            countersinks=tuple(sorted(sizes, key=lambda z: (z.through_radius_mm, z.outer_radius_mm, z.angle_deg))),
        )

    @classmethod
    def from_dict(cls, d: Any, where: str = "hole_sizes_mm") -> HoleSizes:
        """From a rig file's mapping (``max_outer_diameter_mm``, ``min_through_diameter_mm``,
        ``min_spacing_mm``, ``max_depth_mm``); raises :class:`countersink.camera.ConfigError`."""
        keys = ("max_outer_diameter_mm", "min_through_diameter_mm", "min_spacing_mm", "max_depth_mm")
        if not isinstance(d, dict):
            raise ConfigError(f"{where}: expected a mapping with {', '.join(keys)}, got {d!r}")
        unknown = [k for k in d if k not in keys]
        if unknown:
            raise ConfigError(f"{where}.{unknown[0]}: unknown field; expected {', '.join(keys)}")
        vals = {}
        for k in keys:
            if k not in d:
                raise ConfigError(f"{where}.{k}: missing; expected a positive number of mm")
            v = d[k]
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v) or v < 0:
                raise ConfigError(f"{where}.{k}: expected a positive number of mm, got {v!r}")
            vals[k] = float(v)
        try:
            return cls(
                max_outer_radius_mm=0.5 * vals["max_outer_diameter_mm"],
                min_inner_radius_mm=0.5 * vals["min_through_diameter_mm"],
                min_spacing_mm=vals["min_spacing_mm"],
                max_depth_mm=vals["max_depth_mm"],
            )
        except ValueError as exc:
            raise ConfigError(f"{where}: {exc}") from None

    def to_dict(self) -> dict[str, float]:
        """The rig-file form (diameters), the inverse of :meth:`from_dict`."""
        return {
            "max_outer_diameter_mm": 2.0 * self.max_outer_radius_mm,
            "min_through_diameter_mm": 2.0 * self.min_inner_radius_mm,
            "min_spacing_mm": self.min_spacing_mm,
            "max_depth_mm": self.max_depth_mm,
        }


#: Envelope of the shipped part family (workpieces A, B, C; ``HoleSizes.from_workpiece`` of each):
#: largest countersink R 2.6034 mm (A), smallest bore r 1.25 mm (B, C), nut-plate pitch 6.35 mm (B, C),
#: deepest countersink 0.80 mm (A). Used only when neither the part nor the sweep file says more.
DEFAULT_HOLE_SIZES = HoleSizes(
    max_outer_radius_mm=2.6034, min_inner_radius_mm=1.25, min_spacing_mm=6.35, max_depth_mm=0.80
)

#: Full width of a warped edge from the pixel grid and the optics alone, px: the event's pixel address
#: quantises its position over 1 px, the lens blur (PSF sigma 0.3-0.5 px for a diffraction-limited f/1.4-2.8
#: lens on 9-18 um pixels) spreads it by about 1 px either side. Motion adds :func:`edge_width_px`'s
#: jitter term.
STATIC_EDGE_WIDTH_PX = 3.0
#: Timestamp jitter of a DVS pixel, s: IEBCS's default 50 us (Joubert et al. 2021); v2e's readout is similar.
DEFAULT_TIMESTAMP_JITTER_S = 50e-6
#: Largest offset between the centres of a countersink's two edges that the concentric model absorbs, in
#: units of the edge's own standard deviation (see :func:`pixel_scales`, ``max_fit_distance_px``).
PARALLAX_TOLERANCE_EDGE_SIGMAS = 1.0
#: Largest viewing angle off the optical axis at which a hole's events join its fit, degrees. From the
#: sensitivity study in docs/scales.md (workpieces A, B, C at 0.1-2 m/s, fit windows of 10, 20, 40 px and the
#: parallax bound of 114-130 px at F = 888.9 px): wider windows lower sigma_d at 0.1 m/s (0.0069 -> 0.0046 mm on
#: A) but the appearance of a hole changes off the axis (the camera-mounted light's angle on the cone wall,
#: the bore wall coming into view), which at 1-2 m/s moved the depth bias from -0.007/-0.012 mm (20 px) to
#: -0.025/-0.062 mm (130 px) and let a circle inside a pilot hole's bore pass for a second edge. 1.3 deg is the
#: 20 px window at the development rig (8 mm lens, 9 um pixels), the best compromise over that grid.
VIEW_ANGLE_TOLERANCE_DEG = 1.3
#: Largest viewing angle of a hole's closest approach to the principal point (the track's lateral offset, the
#: angle between the optical axis and the ray to the hole's centre when it passes nearest it) at which the hole
#: is measured, degrees; farther, it is ``off_axis``. A separate direction from :data:`VIEW_ANGLE_TOLERANCE_DEG`
#: (the merge window *along* the track, measured from the closest approach): there the hole's appearance
#: changes *within* one fit, here the whole fit sees the hole under one angle. From the off-track sensitivity
#: study in docs/scales.md (workpiece A, lines 0-12 mm beside the row at 0.5 and 1 m/s; benchmarks/off_track.py).
TRACK_OFFSET_VIEW_ANGLE_DEG = 9.4


def edge_width_px(flow_speed_px_s: float, timestamp_jitter_s: float = DEFAULT_TIMESTAMP_JITTER_S) -> float:
    """Full width of a warped edge, px: the static width plus twice the jitter's image motion.

    An event's timestamp error ``dt`` moves its warped position by ``|u| dt`` along the flow; a jitter of
    standard deviation ``s`` widens the edge by about ``+-|u| s`` (2 m/s at F/Z = 9.9 px/mm: 20 k px/s, 50 us:
    +-1 px).
    """
    return STATIC_EDGE_WIDTH_PX + 2.0 * abs(float(flow_speed_px_s)) * float(timestamp_jitter_s)


@dataclass(frozen=True)
class PixelScales:
    """The inspection's pixel scales for one rig (camera, standoff, sweep speed, hole sizes).

    Attributes
    ----------
    px_per_mm : float
        Magnification at the panel surface, ``F / Z``.
    edge_width_px, edge_sigma_px : float
        Full width of a warped edge and its standard deviation (width / sqrt(12), a uniform spread).
    bandwidth_px : float
        Mean-shift bandwidth.
    max_hole_radius_px : float
        Largest 90th-percentile distance of a cluster's pixels from its centroid for one hole.
    min_cluster_px : int
        Fewest active pixels of a hole's cluster.
    gate_px : float
        Tracking gate.
    min_edge_separation_px : float
        Smallest ``R - r`` that resolves two edges.
    max_fit_distance_px : float
        Half-width of the merge window along the track: an observation whose centre is within this distance of
        the hole's closest approach to the principal point is merged into the fit (and a fit instant farther
        along the track than this from the closest approach, a track cut by the sweep's end, is ``off_axis``).
    max_track_offset_px : float
        Farthest distance of a hole's closest approach from the principal point (the track's lateral offset) at
        which the hole is measured; farther, it is ``off_axis``.
    max_edge_radius_px : float
        Largest radius an edge of these holes can have in the image: a larger circle is not one of their edges.
    """

    px_per_mm: float
    edge_width_px: float
    edge_sigma_px: float
    bandwidth_px: float
    max_hole_radius_px: float
    min_cluster_px: int
    gate_px: float
    min_edge_separation_px: float
    max_fit_distance_px: float
    max_track_offset_px: float
    max_edge_radius_px: float


def pixel_scales(
    focal_px: float,
    standoff_mm: float,
    holes: HoleSizes = DEFAULT_HOLE_SIZES,
    *,
    flow_speed_px_s: float = 0.0,
    timestamp_jitter_s: float = DEFAULT_TIMESTAMP_JITTER_S,
    parallax_corrected: bool = True,
) -> PixelScales:
    """Derive every pixel scale of the inspection from physics.

    Parameters
    ----------
    focal_px : float
        Focal length, px (lens focal length / pixel pitch).
    standoff_mm : float
        Optical centre to panel surface, mm.
    holes : HoleSizes
        Expected hole geometry, mm.
    flow_speed_px_s : float
        Image speed of the panel, ``F |v| / Z``, px/s (the nominal sweep's).
    timestamp_jitter_s : float
        Sensor timestamp jitter (standard deviation), s.
    parallax_corrected : bool
        The fitter takes the parallax between a countersink's two edges out off the track
        (``InspectionConfig.correct_parallax``): the lateral bound is then the view angle's alone.

    Returns
    -------
    PixelScales

    Notes
    -----
    With ``s = F / Z`` (px/mm), ``R = s R_max``, ``r = s r_min``, ``D = s D_min``, ``w`` the edge width:

    - bandwidth ``beta``: the middle of ``[R + w/2, D/2]``
      (:func:`countersink.detection.meanshift_bandwidth_bounds_px`: a window must hold a whole ring, and a
      window midway between two holes must not hold as much of them as one on either); ``R + w/2`` where
      the interval is empty (the closest holes then may merge, and the extent gate drops the merged cluster);
    - ``max_hole_radius_px``: midway between the largest 90th-percentile extent of one hole's cluster
      (``R + w/2``: its ring) and the smallest of two merged neighbours (``D/2 + r``: the merged centroid
      lies between them, 90 % of the pooled ring pixels lie beyond half the spacing less one bore radius
      from it... and within half the spacing plus one);
    - ``min_cluster_px = pi r``: half the circumference of the smallest bore, one pixel wide (a moving hole
      shows at least the trailing half of its edge in one polarity);
    - ``gate_px = beta``: a detection within one bandwidth of a track's prediction lies in the same
      mean-shift window; two holes are at least ``2 beta`` apart, so it never takes a neighbour's detection;
    - ``min_edge_separation_px = w``: two edges closer than one edge width merge into one ridge;
    - ``max_edge_radius_px = R + w``: no edge of these holes lies farther out (a larger "outer edge" of a
      plain hole is texture, a scratch or a neighbour's ring);
    - ``max_fit_distance_px`` (the merge window along the track, about the closest approach): the smaller of
      two bounds. Parallax: the bore's edge (at ``Z + Z'``) moves with the flow ``F |v| / (Z + Z')``, slower than
      the surface edge the events are warped with, so merging an observation ``s`` px along the track from the
      fit instant smears the bore's edge by ``s Z' / (Z + Z')``; up to ``k sigma_e (Z + Z'_max) / Z'_max`` that
      is at most ``k`` edge sigmas (``k`` = :data:`PARALLAX_TOLERANCE_EDGE_SIGMAS`). Appearance:
      ``F tan(theta_max)`` with ``theta_max`` = :data:`VIEW_ANGLE_TOLERANCE_DEG` (a sensitivity study; the
      binding bound on the development rig).
    - ``max_track_offset_px`` (the lateral offset of the closest approach from the principal point):
      ``F tan(theta_off)`` with ``theta_off`` = :data:`TRACK_OFFSET_VIEW_ANGLE_DEG` (the off-track sensitivity
      study). A centre ``d`` px from the principal point has its bore's edge displaced against the surface edge
      by ``d Z' / (Z + Z')`` toward the principal point; the fitter moves the bore's points back by it
      (:func:`countersink.measure.parallax_corrected`). Without that (``parallax_corrected`` False) the
      concentric model absorbs the offset only up to ``k`` edge sigmas: the same parallax bound as above then
      applies too.
    """
    if not (math.isfinite(focal_px) and focal_px > 0):
        raise ValueError(f"focal_px must be positive, got {focal_px}")
    if not (math.isfinite(standoff_mm) and standoff_mm > 0):
        raise ValueError(f"standoff_mm must be positive, got {standoff_mm}")
    from countersink.detection import meanshift_bandwidth_bounds_px

    s = float(focal_px) / float(standoff_mm)
    w = edge_width_px(flow_speed_px_s, timestamp_jitter_s)
    sigma = w / math.sqrt(12.0)
    big_r = holes.max_outer_radius_mm * s
    small_r = holes.min_inner_radius_mm * s
    spacing = holes.min_spacing_mm * s
    lo, hi = meanshift_bandwidth_bounds_px(big_r, spacing, edge_width_px=w)
    beta = 0.5 * (lo + hi) if lo < hi else lo
    one_hole = big_r + 0.5 * w
    merged = 0.5 * spacing + small_r
    max_radius = 0.5 * (one_hole + merged) if merged > one_hole else one_hole + w
    depth = holes.max_depth_mm
    d_max = float(focal_px) * math.tan(math.radians(VIEW_ANGLE_TOLERANCE_DEG))
    offset_max = float(focal_px) * math.tan(math.radians(TRACK_OFFSET_VIEW_ANGLE_DEG))
    if depth > 0:
        parallax = PARALLAX_TOLERANCE_EDGE_SIGMAS * sigma * (standoff_mm + depth) / depth
        d_max = min(d_max, parallax)
        if not parallax_corrected:
            offset_max = min(offset_max, parallax)
    return PixelScales(
        px_per_mm=s,
        edge_width_px=w,
        edge_sigma_px=sigma,
        bandwidth_px=round(beta, 2),
        max_hole_radius_px=round(max_radius, 2),
        min_cluster_px=max(4, int(math.ceil(math.pi * small_r))),
        gate_px=round(beta, 2),
        min_edge_separation_px=w,
        max_fit_distance_px=d_max,
        max_track_offset_px=offset_max,
        max_edge_radius_px=round(big_r + w, 2),
    )
