"""One vocabulary of quality flags: every flag a hole result can carry, and which of them void a verdict.

A flag is a string on the bus, in the database, in JSON and CSV, so :class:`QualityFlag` is a
:class:`enum.StrEnum`: its members *are* those strings (``QualityFlag.OFF_AXIS == "off_axis"``), and code
that reads flags back from any representation compares them with the members. A new flag is added here,
with its meaning and whether it makes a measurement unreliable; :data:`UNRELIABLE_FLAGS` follows.
"""

from __future__ import annotations

from enum import StrEnum


class QualityFlag(StrEnum):
    """Quality flags of a hole result (set by the fitter, :mod:`countersink.pipeline`, or the report service)."""

    #: The hole's closest approach to the principal point is farther than ``InspectionConfig.max_track_offset_px``
    #: (the sweep line too far beside it), or it was fitted farther along its track than the merge window
    #: (``max_fit_distance_px``) from its closest approach (a track cut by the sweep's end): not measured reliably.
    OFF_AXIS = "off_axis"
    #: The single circle of a plain hole covers less than ``min_edge_coverage`` of its angular sectors.
    LOW_COVERAGE = "low_coverage"
    #: The Levenberg-Marquardt fit stopped at its iteration limit.
    NOT_CONVERGED = "not_converged"
    #: Fewer merged events than ``min_fit_events``: no fit, NaN dimensions.
    FEW_EVENTS = "few_events"
    #: The hole was detected in one batch only.
    SINGLE_BATCH = "single_batch"
    #: The fitted circle is larger than the cluster holding its points: not the hole's edge, not measured.
    RADIUS_OUTSIDE_CLUSTER = "radius_outside_cluster"
    #: A different concentric pair is nearly as well supported by the events as the reported one.
    AMBIGUOUS_CIRCLES = "ambiguous_circles"
    #: The two fitted edges are no countersink the part's drawing allows (bore or rim width outside every size's
    #: tolerances by more than the measurement's margin, ``countersink.measure.pair_gate``) and no candidate pair
    #: of edges is: another circle (a texture ring, the bore's far wall) was taken for an edge.
    IMPLAUSIBLE_PAIR = "implausible_pair"
    #: The two fitted edges are no countersink size of the drawing on their rim width alone: the bore is the
    #: drawing's (within its limits and the measurement's margin, ``PairGate.bore_admits``), the rim width outside
    #: every size's tolerance by more than the margin, no other pair of candidate edges is a countersink of the
    #: part, and the fit is otherwise clean (no flag of :data:`UNRELIABLE_FLAGS`: on the axis, unambiguous,
    #: converged). A real depth defect (a cutter stop set wrong leaves the drilled bore as it is), judged on its
    #: depth, a ``fail``; a wrong pair takes a circle inside the cone for the bore (every one on the stress grid
    #: did: ``implausible_pair``). Not unreliable; ``countersink.verdict.compute_verdict`` never passes such a hole.
    OUT_OF_PLAUSIBLE_SIZE = "out_of_plausible_size"
    #: ``edge_correction`` was asked for and the edge model could not be fitted.
    EDGE_MODEL_FAILED = "edge_model_failed"
    #: The standoff measured from the hole's own events (:mod:`countersink.standoff`) differs from the commanded
    #: one by more than ``InspectionConfig.standoff_mismatch_tolerance_mm``: the rig or the panel is not where the
    #: plan says (the hole's dimensions use the measured standoff when it is the better known one).
    STANDOFF_MISMATCH = "standoff_mismatch"
    #: The sweep is outside the speeds the axis tilt's sweep bias was calibrated at (with
    #: :data:`countersink.perpendicularity.CALIBRATED_SPEED_TOLERANCE`): ``axis_tilt_deg`` is NaN, not a tilt
    #: corrected with another speed's bias. The depth is unaffected.
    OUTSIDE_CALIBRATED_SPEEDS = "outside_calibrated_speeds"
    #: Fitter service: the fit (or the thumbnail, or the panel position) raised; the hole is still reported,
    #: ``fit_ok=False``, verdict ``unknown``.
    FITTER_ERROR = "fitter_error"
    #: Fitter service: the rig calibration applied had expired on the day the inspection started (its
    #: ``valid_until`` is before the InspectionStart's UTC date). It is still applied (the result names it in
    #: ``calibration_id``), but no verdict is given on a rig whose qualification lapsed: unreliable.
    CALIBRATION_EXPIRED = "calibration_expired"
    #: Report service: no CAD hole within the matching gate of the measured position.
    NO_CAD_MATCH = "no_cad_match"
    #: Report service: the verdict is ``unknown`` because the result carries a flag of :data:`UNRELIABLE_FLAGS`.
    UNRELIABLE_MEASUREMENT = "unreliable_measurement"
    #: Report service, verdict reasons (``countersink.verdict.compute_verdict``): the CAD hole has no
    #: nominal depth / no tolerance band; the fit failed; a CAD countersink measured as a plain hole; a CAD
    #: plain hole measured as a countersink; the depth is not a number; the depth is outside the tolerance.
    NO_NOMINAL = "no_nominal"
    NO_TOLERANCE = "no_tolerance"
    FIT_FAILED = "fit_failed"
    NOT_DETECTED_AS_COUNTERSINK = "not_detected_as_countersink"
    UNEXPECTED_COUNTERSINK = "unexpected_countersink"
    DEPTH_NOT_FINITE = "depth_not_finite"
    DEPTH_OUT_OF_TOLERANCE = "depth_out_of_tolerance"
    #: Report service, guard-banded decision (ISO 14253-1): verdict ``indeterminate`` because the interval
    #: ``depth +- U`` straddles a tolerance limit (neither conformity nor non-conformity is proved), or because
    #: the result states no uncertainty ``U_depth_mm`` (a sender before issue 14), so no interval can be formed.
    UNCERTAINTY_SPANS_LIMIT = "uncertainty_spans_limit"
    NO_UNCERTAINTY = "no_uncertainty"


#: Flags under which a measurement is not trusted for a pass/fail verdict (verdict ``unknown``).
UNRELIABLE_FLAGS: frozenset[QualityFlag] = frozenset(
    {
        QualityFlag.OFF_AXIS,
        QualityFlag.FEW_EVENTS,
        QualityFlag.NOT_CONVERGED,
        QualityFlag.LOW_COVERAGE,
        QualityFlag.AMBIGUOUS_CIRCLES,
        QualityFlag.RADIUS_OUTSIDE_CLUSTER,
        QualityFlag.CALIBRATION_EXPIRED,
        QualityFlag.IMPLAUSIBLE_PAIR,
    }
)
