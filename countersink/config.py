"""Settings of the inspection (:class:`InspectionConfig`): physical inputs, and the pixel scales derived from them.

Every pixel scale left ``None`` is derived from the rig by :meth:`InspectionConfig.resolved`
(:func:`countersink.scales.pixel_scales`); the detector resolves once per sweep and sends the resolved
configuration with each candidate, so the fitters use the same numbers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Literal

from countersink.scales import DEFAULT_HOLE_SIZES, DEFAULT_TIMESTAMP_JITTER_S, HoleSizes, pixel_scales
from countersink.uncertainty import DEFAULT_ANGLE_TOLERANCE_DEG


@dataclass(frozen=True)
class InspectionConfig:
    """Settings of :func:`inspect_events` / :class:`SweepInspector`.

    Attributes
    ----------
    batch_events : int
        N_e, events per batch (paper: 10 000; see module docstring).
    hole_sizes : HoleSizes or None
        Expected hole geometry on the part, mm (:class:`countersink.scales.HoleSizes`): from the workpiece CAD
        (:func:`config_for_workpiece`) or the sweep file; None: the shipped part family's envelope
        (:data:`countersink.scales.DEFAULT_HOLE_SIZES`). Every pixel scale below that is None is derived from it,
        the camera's focal length and the standoff (:meth:`resolved`, :func:`countersink.scales.pixel_scales`).
    timestamp_jitter_s : float
        Sensor timestamp jitter, s: widens a warped edge by the jitter times the flow.
    bandwidth_px : float or None
        Mean-shift bandwidth beta, px; None: derived (the middle of the admissible interval
        :func:`countersink.detection.meanshift_bandwidth_bounds_px` of the hole sizes at this magnification:
        it must hold the largest ring and stay below half the closest centre spacing). Non-integer in
        practice, which avoids distance ties.
    clustering : {"fast", "sklearn"}
        Mean-shift implementation (:func:`countersink.detection.cluster_meanshift`); scikit-learn's
        ``MeanShift`` is the reference, "fast" gives the same clusters on the pixel grid.
    voting : {"nearest", "bilinear"}
        IWE voting used for detection (paper: nearest pixel).
    iwe_threshold : float
        Minimum events per pixel of an active pixel.
    opening_kernel_px : int
        Side of the square opening element (2 removes specks and 1-px streaks of hot pixels).
    min_cluster_px : int or None
        Clusters with fewer active pixels are dropped; None: half the circumference of the smallest bore.
    min_cluster_events : int
        Clusters with fewer events are not reported to the tracker.
    max_hole_radius_px : float or None
        Clusters whose 90th-percentile distance of a pixel from the centroid exceeds this are not
        holes (two holes merged, texture blobs). A percentile, because mean-shift assigns stray
        texture pixels to the nearest mode and the maximum is set by them. None: midway between one
        hole's extent and two merged neighbours' (:func:`countersink.scales.pixel_scales`).
    border_margin_px : float
        A cluster with an active pixel closer than this to the image border is cut by the field of
        view and is not reported.
    gate_px, max_missed, min_batches : tracking, see :class:`countersink.tracking.HoleTracker`; ``gate_px``
        None: the bandwidth (a detection in the prediction's mean-shift window; never a neighbour's).
        (its ``min_detection_fraction`` keeps the tracker's default; tracks dropped by either rule are
        counted in ``HoleDetector.tracker.n_dropped``).
    fit_batches : int
        Observations nearest the principal point merged for the fit of a hole with fewer than this many
        observations within ``max_fit_distance_px`` of its closest approach (a fast sweep, or a track cut by the
        sweep's end).
    max_fit_points : int
        Merged events beyond this are thinned by a fixed stride before the fit, which bounds its cost (linear
        in the points: at most ``1 + 4 restart_rounds`` Levenberg-Marquardt fits of at most this many points).
        Sensitivity study (docs/scales.md; A, B, C at 0.1-2 m/s): 4 000 points raised the depth error's
        spread on A at 0.5 m/s from 0.0081 to 0.0102 mm; 6 000 and 12 000 gave the same errors within
        0.001 mm everywhere up to 1 m/s, and 6 000 halves the fit's cost.
    loss : {"huber", "ols", "tukey"}
        Robust loss of the circle fit (paper: Huber).
    residual : {"geometric", "algebraic"}
        Circle-fit residual (see :mod:`countersink.fitting`).
    delta : float or "mad"
        Loss threshold.
    perspective_depth : bool
        ``HoleResult.depth_mm`` is the perspective-corrected depth (default) or the paper's.
    angle_deg : float
        Included countersink angle phi.
    min_fit_events : int
        Fewer merged points: the hole is reported with ``fit_ok=False`` and NaN dimensions.
    seed_polarity : int
        Polarity of the events used for the seed fit (+1: ON; 0: all events). A dark bore keeps
        emitting OFF events after the leading edge passed (they warp *inside* the bore, thousands per
        batch, more than the inner edge holds); the ON events of a dark hole on a brighter panel are
        only on the edges. The seed fit on them gives the circles, the final fit uses every event
        within the gates.
    fit_polarity : int
        0 (default): final fit on events of both polarities; +1 / -1: on that polarity only.
    seed_peak_ratio : float
        Second radial-histogram peak must be this high relative to the first to seed two edges.
    bore_gate_px, outer_gate_px : float
        Final fit on the events with ``r_seed - bore_gate <= d <= R_seed + outer_gate`` (distance
        ``d`` to the seed centre): the bore interior and the surrounding texture are not edges.
        ``bore_gate_px = 1.5`` because the bore's trailing OFF events start right at the inner edge:
        on the development sweep (workpiece A, 0.5 m/s, seed 1) a 3 px gate biased ``r`` by
        -0.3 to -0.6 px (depth +0.01 to +0.05 mm), 1.5 px by -0.1 to -0.2 px.
    min_edge_separation_px : float or None
        The width of a warped edge, px: ``R - r`` below it is one edge, not a countersink, and half of it is
        the band of :func:`countersink.edge_test.edge_evidence`. None: derived
        (:func:`countersink.scales.edge_width_px`).
    edge_decision : {"arc_test", "fractions"}
        How two edges are told from one. "arc_test" (default): each circle must show an edge in enough
        angular sectors at the false-call rate ``edge_false_call_rate`` (a statistical test against the
        locally uniform density of its surroundings, :mod:`countersink.edge_test`; a partial outer ring
        counts). "fractions": the former rule
        (``min_edge_fraction``, ``min_edge_coverage``), kept as the reference the test is compared with.
    edge_false_call_rate : float
        Probability that a circle through locally uniform events is called an edge.
    min_edge_fraction, min_edge_coverage : float
        The "fractions" rule: each edge must hold this fraction of the fitted points and cover this
        fraction of the angular sectors.
    max_fit_distance_px : float or None
        The merge window along the track: observations whose centre was within this of the hole's closest
        approach to the principal point are merged for the fit (at the crossing instant); a hole fitted farther
        along its track than this from its closest approach (a track cut by the sweep's end) is flagged
        ``"off_axis"``. None: ``F tan`` :data:`countersink.scales.VIEW_ANGLE_TOLERANCE_DEG`, or less where the
        bore edge's parallax smear over the window, ``s Z' / (Z + Z')``, would exceed the edge's standard
        deviation (:func:`countersink.scales.pixel_scales`).
    max_track_offset_px : float or None
        A hole whose closest approach to the principal point is farther than this (the track's lateral offset:
        the sweep line beside the row of holes) is flagged ``"off_axis"`` and not measured. None: ``F tan``
        :data:`countersink.scales.TRACK_OFFSET_VIEW_ANGLE_DEG` (docs/scales.md, the off-track study); with
        ``correct_parallax`` off, or less where the two edges' parallax offset, ``d Z' / (Z + Z')``, would exceed
        the edge's standard deviation.
    correct_parallax : bool
        A countersink fitted farther from the principal point than ``max_fit_distance_px`` (a sweep line beside the
        row) has its bore's points moved by the parallax between its two edges, ``(c - p) Z' / (Z + Z')`` with
        ``Z'`` from a first fit, and is fitted again (:func:`countersink.measure.parallax_corrected`). Off: one
        concentric fit, the edges' offset left in it (docs/scales.md, the off-track study).
    max_edge_radius_px : float or None
        A two-edge fit whose outer circle is larger than this is no countersink of the expected sizes (a plain
        hole's bore paired with texture or a scratch): the hole is fitted with one circle. None: the largest
        outer radius of the hole sizes plus an edge width.
    edge_correction : bool
        Replace the concentric radii of a countersink by the edge-model radii
        (:func:`countersink.edge_model.corrected_radii`: split-centre fit against polarity-dependent
        latency, event-profile fit against the log-threshold contrast bias). Off: on the
        development sweeps it did not reduce the bias (docs/evaluation.md, "edge localisation bias").
    restart_half_ring : bool
        Re-fit a two-edge result from its two neighbouring local minima along the axis of the seed
        polarity's half rings and keep the pair best supported by all points
        (:func:`_best_concentric_pair`; a centroid a few px off otherwise lets the inner circle lock
        onto the outer edge's leading arc).
    restart_rounds : int
        The restart is repeated from its best pair while that pair changes (at most this many rounds):
        one restart moves the centre by ``(R - r) / 2``, and a centroid pulled off by the bore's OFF
        events or a scratch in the cluster can be further off than that (A-G03-R of workpiece A at
        0.1 and 0.2 m/s, seed 2: centroid 8 px off; one round left the inner circle between the edges
        and the hole was reported as a plain hole).
    merge_fragments : bool
        Detections of one batch whose centres are closer than twice ``bandwidth_px`` are fragments
        of one hole and are merged (events pooled, centre the event-weighted mean). The bandwidth is
        chosen below half the closest centre spacing, so two holes are never that close; mean-shift
        can still split one hole's events into two modes when a scratch or the bore's OFF blob adds
        mass to one side (pilot holes of workpiece B at 0.05-0.1 m/s: a 29 px apart pair of modes in
        some batches), and the fragment became a spurious track (a false or duplicate detection). The
        tracker applies the same rule to whole tracks (``HoleTracker(fragment_distance_px=2 beta)``): a track
        seen in the same batches as a stronger one within ``2 beta`` joins it, or is dropped and counted if
        that hole was already reported.
    support_band_px : float
        Half-width of the band about each circle in which a point supports a pair (a warped edge is
        about 1 px wide, see ``bandwidth_px``).
    ambiguous_support_ratio : float
        A different pair (centre more than ``support_band_px`` away) with at least this fraction of
        the best support sets the ``"ambiguous_circles"`` flag. On the development sweeps the
        runner-up of a good fit had at most 0.7 of its support.
    measure_standoff : bool
        Measure the standoff at each hole from its own events (:mod:`countersink.standoff`: the flow scale that
        sharpens the hole's surface edge) and use it for the hole's dimensions when its uncertainty is below
        ``standoff_u_mm``.
    standoff_u_mm : float
        Standard uncertainty of the commanded standoff, mm: the robot's positioning and the fixture's flatness
        at the hole. 0.5 mm: an industrial arm's absolute accuracy of about +-1 mm (uncompensated, ISO 9283)
        read as a uniform +-0.9 mm, the example of issue 14; the search for the measured standoff spans
        ``STANDOFF_SEARCH_SIGMAS`` of it.
    standoff_mismatch_tolerance_mm : float
        A measured standoff farther than this from the commanded one (both finite) sets the flag
        ``"standoff_mismatch"``: the rig's standoff is mis-set or the panel is not where the plan says. 1 mm
        is twice ``standoff_u_mm`` and more than 4 times the measurement's spread on the development sweeps
        (docs/standoff.md), so a correct rig raises it rarely.
    measure_tilt : bool
        Measure each countersink's axis tilt (:mod:`countersink.perpendicularity`). Off by default (then
        ``axis_tilt_deg`` is NaN): it costs about as much as the standoff, and it needs ``tilt_sweep_bias_mm``.
    tilt_sweep_bias_mm : float or None
        The inner edge's offset against the rim's along the sweep's direction on perpendicular holes, mm: the DVS
        pixel puts a dark bore's edge events a fixed distance behind the bright rim's (one event per pixel per
        edge at the first threshold crossing, and the photoreceptor's lag), which reads as a tilt (0.75-1.4 deg
        on perpendicular holes at 0.5 m/s uncorrected, docs/standoff.md). A property of the sensor, the lighting
        and the speed, calibrated on a reference part with perpendicular holes at the production speed
        (``countersink calibrate --perpendicular-holes``: the calibration file's ``tilt_sweep_bias_mm``). None
        (default): not calibrated, ``axis_tilt_deg`` is NaN even with ``measure_tilt``.
    u_tilt_sweep_bias_mm : float
        Standard uncertainty of ``tilt_sweep_bias_mm``, mm; its share along the offset enters ``u_axis_tilt_deg``.
    tilt_offset_scatter_mm : float
        The scatter of the two edges' centre offset beyond the fits' stated uncertainty, per component, mm, from
        the same calibration (perpendicular holes across the sweep, where the bias is not): added in quadrature to
        the offset's uncertainty, so that ``u_axis_tilt_deg`` states the tilt's repeatability, not only the
        fits' independent-event noise (about a third of it on the simulator). 0: the fits' alone.
    tilt_calibrated_speeds_m_s : (float, float) or None
        The slowest and fastest sweep the tilt's bias was calibrated at, m/s (the calibration file's
        ``tilt_sweep_bias.speeds_m_s``): a sweep outside them (with
        :data:`countersink.perpendicularity.CALIBRATED_SPEED_TOLERANCE`) gives a NaN tilt and the flag
        ``"outside_calibrated_speeds"``. None (default): not checked.
    angle_tolerances_deg : tuple of (float, float)
        The countersink angle's tolerance per hole size, ``(through_diameter_mm, a_deg)`` pairs: the half-width
        ``a`` of ``phi +- a`` that the depth's uncertainty budget uses for a countersink whose measured bore is
        nearest that diameter (:meth:`angle_tolerance_deg_for`). From the workpiece's
        ``countersink_angle_tolerance_deg`` (:func:`config_for_workpiece`); empty (the default): the budget's
        default (:data:`countersink.uncertainty.DEFAULT_ANGLE_TOLERANCE_DEG`).
    """

    batch_events: int = 10_000
    hole_sizes: HoleSizes | None = None
    timestamp_jitter_s: float = DEFAULT_TIMESTAMP_JITTER_S
    bandwidth_px: float | None = None
    clustering: Literal["fast", "sklearn"] = "fast"
    voting: Literal["nearest", "bilinear"] = "nearest"
    iwe_threshold: float = 1.0
    opening_kernel_px: int = 2
    min_cluster_px: int | None = None
    min_cluster_events: int = 300
    max_hole_radius_px: float | None = None
    border_margin_px: float = 2.0
    gate_px: float | None = None
    max_missed: int = 6
    min_batches: int = 5
    fit_batches: int = 3
    max_fit_points: int = 6_000
    loss: Literal["huber", "ols", "tukey"] = "huber"
    residual: Literal["algebraic", "geometric"] = "geometric"
    delta: float | Literal["mad"] = "mad"
    perspective_depth: bool = True
    angle_deg: float = 100.0
    min_fit_events: int = 50
    seed_polarity: int = 1
    seed_peak_ratio: float = 0.1
    fit_polarity: int = 0
    bore_gate_px: float = 1.5
    outer_gate_px: float = 4.0
    min_edge_separation_px: float | None = None
    edge_decision: Literal["arc_test", "fractions"] = "arc_test"
    edge_false_call_rate: float = 1e-3
    min_edge_fraction: float = 0.05
    min_edge_coverage: float = 0.25
    max_fit_distance_px: float | None = None
    max_track_offset_px: float | None = None
    correct_parallax: bool = True
    max_edge_radius_px: float | None = None
    edge_correction: bool = False
    restart_half_ring: bool = True
    restart_rounds: int = 4
    merge_fragments: bool = True
    support_band_px: float = 1.0
    ambiguous_support_ratio: float = 0.85
    measure_standoff: bool = True
    standoff_u_mm: float = 0.5
    standoff_mismatch_tolerance_mm: float = 1.0
    measure_tilt: bool = False
    tilt_sweep_bias_mm: float | None = None
    u_tilt_sweep_bias_mm: float = 0.0
    tilt_offset_scatter_mm: float = 0.0
    tilt_calibrated_speeds_m_s: tuple[float, float] | None = None
    angle_tolerances_deg: tuple[tuple[float, float], ...] = ()

    def __post_init__(self) -> None:
        if self.batch_events < 100:
            raise ValueError(f"batch_events must be >= 100, got {self.batch_events}")
        try:  # from JSON (config_json on the bus, rig files): lists of two numbers
            pairs = tuple((float(d), float(a)) for d, a in self.angle_tolerances_deg)
        except (TypeError, ValueError):
            raise ValueError(
                "angle_tolerances_deg must be (through_diameter_mm, tolerance_deg) pairs, "
                f"got {self.angle_tolerances_deg!r}"
            ) from None
        for d, a in pairs:
            if not (math.isfinite(d) and d > 0 and math.isfinite(a) and a > 0):
                raise ValueError(f"angle_tolerances_deg: ({d}, {a}) must be a diameter > 0 mm and a tolerance > 0 deg")
        object.__setattr__(self, "angle_tolerances_deg", pairs)
        if isinstance(self.hole_sizes, dict):  # from JSON (config_json on the bus, rig files)
            object.__setattr__(self, "hole_sizes", HoleSizes(**self.hole_sizes))
        for name in _DERIVED_PX:
            v = getattr(self, name)
            if v is not None and not v > 0:
                raise ValueError(f"{name} must be positive (or null: derived from the rig), got {v}")
        if self.fit_batches < 1:
            raise ValueError(f"fit_batches must be >= 1, got {self.fit_batches}")
        if self.max_fit_points < 100:
            raise ValueError(f"max_fit_points must be >= 100, got {self.max_fit_points}")
        if not 0.0 < self.edge_false_call_rate < 0.5:
            raise ValueError(f"edge_false_call_rate must be in (0, 0.5), got {self.edge_false_call_rate}")
        b = self.tilt_sweep_bias_mm
        if b is not None and not math.isfinite(b):
            raise ValueError(f"tilt_sweep_bias_mm must be a finite number of mm (or null: uncalibrated), got {b}")
        sp = self.tilt_calibrated_speeds_m_s
        if sp is not None and not (len(sp) == 2 and all(math.isfinite(x) for x in sp) and 0 < sp[0] <= sp[1]):
            raise ValueError(f"tilt_calibrated_speeds_m_s must be finite speeds 0 < lo <= hi (m/s) or null, got {sp}")
        for name in ("u_tilt_sweep_bias_mm", "tilt_offset_scatter_mm"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) >= 0):
                raise ValueError(f"{name} must be a finite number of mm >= 0, got {getattr(self, name)}")
        for name in ("standoff_u_mm", "standoff_mismatch_tolerance_mm"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be a positive number of mm, got {getattr(self, name)}")

    def angle_tolerance_deg_for(self, through_diameter_mm: float) -> float | None:
        """The angle tolerance (half-width, deg) of the listed hole size nearest a measured bore diameter (mm).

        None where none is listed or the diameter is not finite: the budget's default then applies. Nearest is
        unambiguous on a real part: its countersink sizes differ by far more than a bore's measurement error
        (rivet sizes 0.8 mm apart against hundredths of a mm).
        """
        if not self.angle_tolerances_deg or not math.isfinite(through_diameter_mm):
            return None
        return min(self.angle_tolerances_deg, key=lambda p: abs(p[0] - through_diameter_mm))[1]

    @property
    def is_resolved(self) -> bool:
        """Every pixel scale is concrete (:meth:`resolved` was applied, or all were given)."""
        return all(getattr(self, name) is not None for name in _DERIVED_PX)

    def resolved(self, focal_px: float, standoff_mm: float, flow_speed_px_s: float = 0.0) -> InspectionConfig:
        """This configuration with every pixel scale left ``None`` derived from the rig.

        The derivations are :func:`countersink.scales.pixel_scales` (hole sizes: ``hole_sizes``, else
        :data:`countersink.scales.DEFAULT_HOLE_SIZES`); a scale given explicitly is kept.

        Parameters
        ----------
        focal_px : float
            Camera focal length, px.
        standoff_mm : float
            Optical centre to panel, mm.
        flow_speed_px_s : float
            Nominal image speed of the panel, px/s (widens the edges by the timestamp jitter).
        """
        if self.is_resolved:
            return self
        sc = pixel_scales(
            focal_px,
            standoff_mm,
            self.hole_sizes or DEFAULT_HOLE_SIZES,
            flow_speed_px_s=flow_speed_px_s,
            timestamp_jitter_s=self.timestamp_jitter_s,
            parallax_corrected=self.correct_parallax,
        )
        derived = {name: getattr(sc, name) for name in _DERIVED_PX if getattr(self, name) is None}
        return replace(self, **derived)


#: The pixel scales of :class:`InspectionConfig` derived from the rig (:func:`countersink.scales.pixel_scales`)
#: unless given explicitly.
_DERIVED_PX = (
    "bandwidth_px",
    "min_cluster_px",
    "max_hole_radius_px",
    "gate_px",
    "min_edge_separation_px",
    "max_fit_distance_px",
    "max_track_offset_px",
    "max_edge_radius_px",
)


def config_for_workpiece(config: InspectionConfig, workpiece) -> InspectionConfig:
    """``config`` with the hole sizes of this workpiece's CAD (:meth:`countersink.scales.HoleSizes.from_workpiece`).

    The pixel scales then follow this part (its largest outer radius, smallest bore, closest spacing and
    deepest countersink) on whatever camera and standoff inspect it (:meth:`InspectionConfig.resolved`). A real
    inspection knows the part it sweeps, so this uses no measurement.

    Parameters
    ----------
    config : InspectionConfig
    workpiece : countersink.workpiece.Workpiece
    """
    if not list(workpiece.holes):
        return config
    return replace(
        config, hole_sizes=HoleSizes.from_workpiece(workpiece), angle_tolerances_deg=angle_tolerances(workpiece)
    )


def angle_tolerances(workpiece) -> tuple[tuple[float, float], ...]:
    """``(through_diameter_mm, tolerance_deg)`` of each countersink size of a workpiece (for ``angle_tolerances_deg``).

    Empty when no countersink states ``countersink_angle_tolerance_deg`` (the budget's default applies to all).
    Otherwise every size is listed, so that a bore is never matched to another size's tolerance: a size whose
    holes state none gets the budget's default, and holes of one size stating different tolerances give the
    largest (the conservative one).
    """
    holes = list(workpiece.countersinks)
    if all(h.countersink_angle_tolerance_deg is None for h in holes):
        return ()
    by_size: dict[float, float] = {}
    for h in holes:
        tol = h.countersink_angle_tolerance_deg
        a = DEFAULT_ANGLE_TOLERANCE_DEG if tol is None else tol
        by_size[h.through_diameter_mm] = max(a, by_size.get(h.through_diameter_mm, 0.0))
    return tuple(sorted(by_size.items()))
