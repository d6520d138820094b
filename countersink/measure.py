"""The fitter's half of the inspection: one candidate's events -> two concentric edges (or one) -> dimensions.

:func:`measure_candidate` is a pure function of a :class:`countersink.detector.HoleCandidate`, the camera, the
standoff and the (resolved) :class:`countersink.config.InspectionConfig`:

1. seed on one polarity (radial histogram, a gated fit), gate, robust two-circle fit on all events
   (:func:`countersink.fitting.fit_concentric_circles`, Huber by default), restarted from the neighbouring minima
   of a half-ring fit while a better-supported pair exists (a bounded number of rounds);
2. two edges or one: each circle must show an edge at the stated false-call rate
   (:func:`countersink.edge_test.edge_evidence`), and the outer one lie within the hole sizes; otherwise the hole
   is fitted with one circle (:func:`countersink.fitting.fit_circle`) and reported as a plain hole;
3. depth (:func:`countersink.depth.estimate_depth`): perspective-corrected and the paper's formula.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
from scipy.special import ndtri

from countersink.camera import CameraIntrinsics
from countersink.config import InspectionConfig
from countersink.depth import estimate_depth
from countersink.detector import HoleCandidate
from countersink.edge_test import edge_evidence, scan_edge_radii
from countersink.fitting import _circle_params, _concentric_params, fit_circle, fit_concentric_circles
from countersink.flags import UNRELIABLE_FLAGS, QualityFlag
from countersink.perpendicularity import OUTSIDE_CALIBRATED_SPEEDS, measure_axis_tilt
from countersink.resultfields import ResultField, numpy_attributes, result_field, result_fields
from countersink.scales import CountersinkSize
from countersink.standoff import StandoffEstimate, standoff_at_hole
from countersink.uncertainty import BudgetInputs, calibrated_components_mm, hole_uncertainty_mm


@dataclass(frozen=True)
class HoleResult:
    """One hole measured in one sweep.

    Every field is declared with :func:`countersink.resultfields.result_field` (unit, meaning, names outside
    the core): the protobuf message, the report's table and REST model and the CSV are built from these
    declarations (:data:`HOLE_RESULT_FIELDS`), so a field added here reaches all of them. The ``Attributes``
    section below is written from the same declarations.
    """

    hole_number: int = result_field("", "1-based, in sweep order.")
    is_countersink: bool = result_field(
        "", "Two concentric edges found; False for a plain (pilot) hole or a failed fit."
    )
    center_px: tuple[float, float] = result_field(
        "px",
        "Fitted centre (x, y) at t_ref_us.",
        proto=("center_x_px", "center_y_px"),
        columns=("center_x_px", "center_y_px"),
        csv=("center_x_px", "center_y_px"),
    )
    t_ref_us: int = result_field("us", "Reference time of the (nearest) fitted batch.")
    t_closest_us: float = result_field("us", "Time the hole crossed nearest the principal point (from the tracker).")
    r_px: float = result_field("px", "Inner radius (equal to R_px for a plain hole).", columns=("inner_radius_px",))
    R_px: float = result_field("px", "Outer radius.", proto=("big_r_px",), columns=("outer_radius_px",))
    r_mm: float = result_field(
        "mm",
        "Metric inner radius (at the depth of the inner edge when perspective-corrected).",
        columns=("inner_radius_mm",),
    )
    R_mm: float = result_field("mm", "Metric outer radius.", proto=("big_r_mm",), columns=("outer_radius_mm",))
    depth_mm: float = result_field(
        "mm", "Countersink depth (perspective-corrected if configured, else the paper's); 0 for a plain hole."
    )
    depth_paper_mm: float = result_field("mm", "The paper's formula (R_m - r_m) / tan(phi/2); 0 for a plain hole.")
    residual_rms_px: float = result_field("px", "Fit quality: RMS geometric distance of the inliers to their circle.")
    inlier_ratio: float = result_field("1", "Fit quality: fraction of the points within 1 px of their circle.")
    n_events: int = result_field("count", "Points used in the fit.")
    edge_coverage_inner: float = result_field(
        "1", "Angular coverage of the inner edge's inlier points (NaN for a plain hole)."
    )
    edge_coverage_outer: float = result_field("1", "Angular coverage of the outer edge's inlier points.")
    n_inner: int = result_field("count", "Points on the inner edge (0 for a plain hole).")
    n_outer: int = result_field("count", "Points on the outer edge.")
    param_std_px: tuple[float, ...] = result_field(
        "px",
        "Standard errors of (r, R, h, k) (the r and R entries equal for a plain hole).",
        csv=("param_std_r_px", "param_std_R_px", "param_std_h_px", "param_std_k_px"),
    )
    n_batches: int = result_field("count", "Batches in which the hole was detected.")
    n_fit_batches: int = result_field("count", "Batches merged for the fit.")
    t_window_us: tuple[int, int] = result_field(
        "us",
        "First and last timestamp of the fitted events.",
        proto=("t_window_first_us", "t_window_last_us"),
        columns=("t_window_start_us", "t_window_end_us"),
        csv=("t_window_start_us", "t_window_end_us"),
    )
    distance_to_principal_px: float = result_field(
        "px", "Distance of the nearest fitted detection from the principal point."
    )
    fit_ok: bool = result_field("", "A fit was possible and converged.")
    end_reason: str = result_field("", "Why the track closed (tracker).")
    flags: tuple[str, ...] = result_field(
        "",
        "Quality warnings, members of countersink.flags.QualityFlag (their meanings are documented there).",
        default=(),
    )
    standoff_measured_mm: float = result_field(
        "mm",
        "Standoff measured at this hole from its own events (countersink.standoff; NaN when not measured); "
        "the dimensions use it when u_standoff_mm is below InspectionConfig.standoff_u_mm, else the commanded one.",
        default=math.nan,
    )
    u_standoff_mm: float = result_field("mm", "Standard uncertainty of standoff_measured_mm.", default=math.nan)
    axis_tilt_deg: float = result_field(
        "deg",
        "Axis tilt from the panel normal: the inner circle's centre against the rim's "
        "(countersink.perpendicularity), corrected for the sensor's offset along the sweep "
        "(InspectionConfig.tilt_sweep_bias_mm); NaN for a plain hole, when not measured or not calibrated.",
        default=math.nan,
    )
    u_axis_tilt_deg: float = result_field("deg", "Standard uncertainty of axis_tilt_deg.", default=math.nan)
    axis_tilt_azimuth_deg: float = result_field(
        "deg", "Image direction the axis leans towards, from the image x axis.", default=math.nan
    )
    u_depth_mm: float = result_field(
        "mm",
        "Combined standard uncertainty of depth_mm (GUM budget, countersink.uncertainty); NaN when no depth "
        "was measured (a plain hole, a failed fit).",
        columns=("depth_std_uncertainty_mm",),
        default=math.nan,
    )
    U_depth_mm: float = result_field(
        "mm",
        "Expanded uncertainty of depth_mm (k = 2).",
        proto=("big_u_depth_mm",),
        columns=("depth_expanded_uncertainty_mm",),
        default=math.nan,
    )
    calibration_id: str = result_field(
        "",
        "Id of the rig calibration applied to this result (countersink.calibration.apply_calibration: standoff "
        "offset, depth offset and scale, their uncertainty in u_depth_mm); empty when the rig was not calibrated.",
        default="",
    )

    def to_dict(self) -> dict:
        """Plain-python dict (JSON-serialisable)."""
        d = {}
        for k in self.__dataclass_fields__:
            v = getattr(self, k)
            d[k] = list(v) if isinstance(v, tuple) else v
        return d


HOLE_RESULT_FIELDS: tuple[ResultField, ...] = result_fields(HoleResult)
"""The declarations of :class:`HoleResult`'s fields, from which every outside representation is built."""
HoleResult.__doc__ = f"{HoleResult.__doc__.rstrip()}\n\n    " + numpy_attributes(HOLE_RESULT_FIELDS).replace(
    "\n", "\n    "
)


def _seed(pts: np.ndarray, center0: tuple[float, float], c: InspectionConfig) -> np.ndarray | None:
    """Initial ``[r, R, h, k]`` from the peaks of the radial histogram about ``center0``.

    The strongest peak is one edge; the strongest peak at least ``min_edge_separation_px`` away
    and at least ``seed_peak_ratio`` as high is the other (else ``r = R``: one edge). Far more
    robust than 2-means of the radial distances, which texture events and half-rings fool.
    """
    d = np.hypot(pts[:, 0] - center0[0], pts[:, 1] - center0[1])
    step = 0.5
    edges = np.arange(1.0, c.max_hole_radius_px + step, step)
    hist, _ = np.histogram(d, edges)
    if hist.sum() == 0:
        return None
    hist = np.convolve(hist.astype(np.float64), np.array([1.0, 2.0, 3.0, 2.0, 1.0]) / 9.0, mode="same")
    centres = 0.5 * (edges[:-1] + edges[1:])
    i1 = int(np.argmax(hist))
    far = np.abs(centres - centres[i1]) >= c.min_edge_separation_px
    local_max = np.r_[False, (hist[1:-1] >= hist[:-2]) & (hist[1:-1] >= hist[2:]), False]
    cand = np.flatnonzero(far & local_max & (hist >= c.seed_peak_ratio * hist[i1]))
    if cand.size:
        i2 = int(cand[np.argmax(hist[cand])])
        r0, big_r0 = sorted((float(centres[i1]), float(centres[i2])))
    else:
        r0 = big_r0 = float(centres[i1])
    return np.array([r0, big_r0, center0[0], center0[1]])


def _fit_two_circles(
    pts: np.ndarray,
    pol: np.ndarray,
    center0: tuple[float, float],
    c: InspectionConfig,
    info: dict | None = None,
    gate: PairGate | None = None,
):
    """Seed on one polarity (radial histogram, then a gated fit), gate, final fit on all events.

    A two-edge result is checked against its neighbouring local minima (:func:`_best_concentric_pair`);
    ``info["ambiguous"]`` (when ``info`` is given) tells whether a different pair was nearly as well supported.
    With a ``gate`` (:func:`pair_gate`), a two-edge result no countersink of the part can give is re-paired
    from the scan's candidate edges (:func:`_plausible_pair`); ``info["implausible"]`` tells that none was, and
    ``info["bore_admitted"]`` whether the kept pair's bore is still one of the part's (:meth:`PairGate.bore_admits`:
    only its rim width is out, the signature of a real depth defect, :func:`measure_candidate`).
    """
    seed_pts = pts
    if c.seed_polarity:
        sel = pol == np.sign(c.seed_polarity)
        if sel.sum() >= c.min_fit_events:
            seed_pts = pts[sel]
    init = None
    for _ in range(2):  # histogram about the centroid, then about the seed fit's centre
        init = _seed(seed_pts, center0 if init is None else (init[2], init[3]), c)
        if init is None:
            break
        d = np.hypot(seed_pts[:, 0] - init[2], seed_pts[:, 1] - init[3])
        keep = (d >= init[0] - c.bore_gate_px) & (d <= init[1] + c.outer_gate_px)
        if keep.sum() < c.min_fit_events:
            break
        # Only the parameters of the seed fits are used: the params-only cores of fit_circle /
        # fit_concentric_circles (same estimate) skip their quality figures and covariance.
        if init[1] - init[0] < 1e-6:
            p = _circle_params(seed_pts[keep], init[1:], loss="huber", residual=c.residual)[0]
            init = np.array([p[1], p[1], p[2], p[3]])
        else:
            init = _concentric_params(seed_pts[keep], init, loss="huber", residual=c.residual)[0]
    if init is None:
        init = np.array([1.0, 1.0, center0[0], center0[1]])
    elif init[1] - init[0] < c.min_edge_separation_px and c.edge_decision != "fractions":
        init = _second_edge_seed(pts, init, c)
    start = init
    if init[1] - init[0] < 0.5:  # one edge: let the two-circle fit find out, from a split ring
        start = np.array([init[0] - 0.5, init[1] + 0.5, init[2], init[3]])
    fit, gated = _final_fit(pts, pol, init, c, start)
    ambiguous = False
    # Each restart moves the centre by at most (R - r) / 2 along the half-ring axis; a centroid pulled further
    # off (bore OFF blob, a scratch in the cluster) needs more than one step. Repeat while a restart is better
    # supported on all points (the support strictly increases, so this ends; a few rounds suffice).
    for _ in range(c.restart_rounds if c.restart_half_ring else 0):
        if fit.R_px - fit.r_px < c.min_edge_separation_px:
            break
        prev = fit
        fit, gated, ambiguous = _best_concentric_pair(pts, pol, fit, gated, c)
        if fit is prev:
            break
    implausible = bore_admitted = False
    if gate is not None and fit.R_px - fit.r_px >= c.min_edge_separation_px and not gate.admits(fit):
        better = _plausible_pair(pts, pol, fit, c, gate)
        if better is None:
            implausible = True
            bore_admitted = gate.bore_admits(fit)
        else:
            fit, gated = better
            ambiguous = False
    if info is not None:
        info["ambiguous"] = ambiguous
        info["implausible"] = implausible
        info["bore_admitted"] = bore_admitted
    return fit, gated


def _second_edge_seed(pts: np.ndarray, init: np.ndarray, c: InspectionConfig) -> np.ndarray:
    """``init`` with an outer edge the radial histogram did not show, where the sector test finds one.

    The histogram's second peak must reach ``seed_peak_ratio`` of the first: a faint outer ring (a cone wall
    about as bright as the panel, a gap over part of the circumference) on a strong bore does not, and the
    two-circle fit, gated ``outer_gate_px`` beyond the one edge, never sees it. Every circle from one edge
    separation beyond the edge out to the largest edge radius of these holes is tested on all events
    (:func:`countersink.edge_test.scan_edge_radii`, the whole scan at the stated false-call rate); the
    radius with the most sectors showing an edge (the middle of the run that ties) becomes the outer seed.
    Nothing found: ``init`` unchanged (one edge, or two closer than an edge width: unresolved).
    """
    h = _edge_half_width_px(c)
    r0 = float(init[0])
    radii = np.arange(r0 + c.min_edge_separation_px, c.max_edge_radius_px + 1e-9, 0.5 * h)
    if radii.size == 0:
        return init
    n_sig, k_req = scan_edge_radii(
        pts, (float(init[2]), float(init[3])), radii, h, false_call_rate=c.edge_false_call_rate
    )
    best = int(n_sig.max())
    if best < k_req:
        return init
    top = np.flatnonzero(n_sig == best)
    run = top[: int(np.argmax(np.diff(np.r_[top, top[-1] + 2]) > 1)) + 1]  # the first run of tied radii
    return np.array([r0, float(radii[run[len(run) // 2]]), init[2], init[3]])


@dataclass(frozen=True)
class PairGate:
    """The range of concentric pairs the part's countersinks can give on this rig (see :func:`pair_gate`).

    Attributes
    ----------
    sizes : tuple of CountersinkSize
        The part's countersink sizes with their tolerances (:class:`countersink.scales.HoleSizes`).
    focal_px : float
        Focal length ``F``, px.
    standoff_mm : float
        Commanded standoff ``Z``, mm.
    u_standoff_mm : float
        Its standard uncertainty, mm.
    angle_deg : float
        The configured (nominal) included angle the depth is computed with, deg.
    perspective : bool
        The depth model (:func:`countersink.depth.estimate_depth`).
    edge_width_px : float
        Full width ``w`` of a warped edge, px.
    k : float
        Coverage factor of the measurement's own standard uncertainty in the margin.
    """

    sizes: tuple[CountersinkSize, ...]
    focal_px: float
    standoff_mm: float
    u_standoff_mm: float
    angle_deg: float
    perspective: bool
    edge_width_px: float
    k: float

    def admits(self, fit) -> bool:
        """Whether the pair ``(fit.r_px, fit.R_px)`` (with ``fit.param_std_px``, ``fit.cov_rR_px2``) is one of
        the part's countersinks, within the tolerances and the measurement's margin (:func:`pair_gate`)."""
        return self._matches(fit, rim=True)

    def bore_admits(self, fit) -> bool:
        """Whether the pair's bore ``r_m`` alone is one of the part's bores (the bore bound of :func:`pair_gate`,
        the rim width not asked): a pair the gate rejects on its rim width alone has the drawing's bore."""
        return self._matches(fit, rim=False)

    def _matches(self, fit, rim: bool) -> bool:
        """The gate's bounds for some size: the bore's, and the rim width's when ``rim``."""
        r, big_r = float(fit.r_px), float(fit.R_px)
        if not (math.isfinite(r) and math.isfinite(big_r) and big_r > r > 0):
            return False
        sr, sbr = float(fit.param_std_px[0]), float(fit.param_std_px[1])
        cov = float(getattr(fit, "cov_rR_px2", 0.0))
        var_w = sr * sr + sbr * sbr - 2.0 * cov
        u_w_px = math.sqrt(var_w) if math.isfinite(var_w) and var_w > 0 else 0.0
        if not math.isfinite(sr):
            sr = 0.0
        de = estimate_depth(
            r,
            big_r,
            focal_px=self.focal_px,
            standoff_mm=self.standoff_mm,
            angle_deg=self.angle_deg,
            perspective=self.perspective,
        )
        width_mm = de.R_mm - de.r_mm
        z_rel = self.k * self.u_standoff_mm / self.standoff_mm  # scale: both radii scale with Z
        mm_per_px_outer = self.standoff_mm / self.focal_px
        mm_per_px_inner = de.r_mm / r  # (Z + Z') / F perspective-corrected, Z / F otherwise
        m_w = (self.edge_width_px + self.k * u_w_px) * mm_per_px_outer + z_rel * width_mm
        m_r = (0.5 * self.edge_width_px + self.k * sr) * mm_per_px_inner + z_rel * de.r_mm
        for z in self.sizes:
            lo, hi = z.rim_width_range_mm()
            b_lo, b_hi = z.bore_radius_offsets_mm()  # (0.0, 0.0) without a bore tolerance: |dr| <= m_r exactly
            rim_ok = not rim or lo - m_w <= width_mm <= hi + m_w
            if rim_ok and b_lo - m_r <= de.r_mm - z.through_radius_mm <= b_hi + m_r:
                return True
        return False


def pair_gate(camera: CameraIntrinsics, standoff_mm: float, c: InspectionConfig) -> PairGate | None:
    """The physical pair gate of this rig and part; None (the gate is off) when the part's countersink sizes are
    not known (no workpiece CAD: ``c.hole_sizes`` is None, or states only the envelope, as a sweep file's
    ``hole_sizes_mm`` does).

    A measured pair ``(r, R)`` is a countersink of the part when, for one of its sizes (bore ``r_n``, rim width
    range ``[W_lo, W_hi]`` from the depth and angle tolerances, :meth:`CountersinkSize.rim_width_range_mm`),

    - the rim width ``R_m - r_m`` (mm, the depth model's, ``= Z' tan(phi/2)``) lies in
      ``[W_lo - m_W, W_hi + m_W]``, ``m_W = (w + k u(R - r)) Z / F + k (u_Z / Z) W``;
    - the bore ``r_m`` lies within ``m_r = (w/2 + k u(r)) (Z + Z') / F + k (u_Z / Z) r_m`` of the drawing's bore
      limits ``[r_n + d_lo / 2, r_n + d_hi / 2]`` (its ``through_diameter_tolerance_mm`` ``(d_lo, d_hi)``,
      :meth:`CountersinkSize.bore_radius_offsets_mm`; none stated: of ``r_n`` itself).

    ``w`` is the full width of a warped edge (:func:`countersink.scales.edge_width_px`): an edge's events lie
    within ``w/2`` of the edge, so the right pair of edges is off by at most ``w/2`` per edge whatever the edge
    model's bias. ``u`` are the fit's standard errors (sandwich), ``u_Z`` the commanded standoff's
    (``c.standoff_u_mm``), ``k`` the two-sided normal quantile of the edge test's false-call rate
    (``c.edge_false_call_rate``, 1e-3: ``k`` = 3.29), so that noise alone rejects a right pair at most that
    often. A pair outside every size is another circle taken for an edge (a texture ring, the bore's far wall,
    the bore's bottom): not a countersink measurement of this part.
    """
    sizes = c.hole_sizes.countersinks if c.hole_sizes is not None else ()
    if not sizes:
        return None
    return PairGate(
        sizes=tuple(sizes),
        focal_px=float(camera.focal_px),
        standoff_mm=float(standoff_mm),
        u_standoff_mm=float(c.standoff_u_mm),
        angle_deg=float(c.angle_deg),
        perspective=bool(c.perspective_depth),
        edge_width_px=float(c.min_edge_separation_px),
        k=float(ndtri(1.0 - 0.5 * c.edge_false_call_rate)),
    )


def _plausible_pair(pts: np.ndarray, pol: np.ndarray, fit, c: InspectionConfig, gate: PairGate):
    """A re-fit ``(fit, gated)`` from the best-supported pair of candidate edges that the gate admits, or None.

    The candidate edges are the circles about ``fit``'s centre that show an edge in the sector test
    (:func:`countersink.edge_test.scan_edge_radii`, all events, the whole scan at the stated false-call rate):
    the middle of each run of passing radii, plus the fit's own two radii. Every pair of them at least an edge
    width apart that the gate admits (with the fit's standard errors) is ranked by its support on all points
    (:func:`_pair_support`); the best is re-fitted (:func:`_final_fit`) and kept when the re-fit is still
    admitted and both its circles show an edge (:func:`_two_edges_present`).
    """
    h = _edge_half_width_px(c)
    centre = (float(fit.h_px), float(fit.k_px))
    radii = np.arange(2.0 * h, c.max_edge_radius_px + 1e-9, 0.5 * h)
    if radii.size == 0:
        return None
    n_sig, k_req = scan_edge_radii(pts, centre, radii, h, false_call_rate=c.edge_false_call_rate)
    edges = [float(fit.r_px), float(fit.R_px)]
    ok = np.flatnonzero(n_sig >= k_req)
    if ok.size:
        for run in np.split(ok, np.flatnonzero(np.diff(ok) > 1) + 1):
            edges.append(float(radii[run[len(run) // 2]]))
    pairs = []
    for i, a in enumerate(edges):
        for b in edges[i + 1 :]:
            r, big_r = min(a, b), max(a, b)
            if big_r - r < c.min_edge_separation_px or (r, big_r) == (fit.r_px, fit.R_px):
                continue
            hyp = replace(fit, r_px=r, R_px=big_r)
            if gate.admits(hyp):
                pairs.append((_pair_support(pts, hyp, c.support_band_px), r, big_r))
    if not pairs:
        return None
    _, r, big_r = max(pairs)  # only the best-supported admitted pair is re-fitted (one more fit: a cost bound)
    f, g = _final_fit(pts, pol, np.array([r, big_r, centre[0], centre[1]]), c)
    return (f, g) if f.converged and gate.admits(f) and _two_edges_present(pts, pol, f, c) else None


def _final_fit(pts: np.ndarray, pol: np.ndarray, init: np.ndarray, c: InspectionConfig, start=None):
    """Gate about ``init`` (bore gate inside ``r``, outer gate outside ``R``), fit both circles from ``start``."""
    d = np.hypot(pts[:, 0] - init[2], pts[:, 1] - init[3])
    keep = (d >= init[0] - c.bore_gate_px) & (d <= init[1] + c.outer_gate_px)
    if c.fit_polarity:
        keep &= pol == np.sign(c.fit_polarity)
    gated = pts[keep] if keep.sum() >= c.min_fit_events else pts
    start = init if start is None else start
    return fit_concentric_circles(gated, loss=c.loss, residual=c.residual, delta=c.delta, init=start), gated


def _pair_support(pts: np.ndarray, fit, band_px: float) -> float:
    """MSAC support of a concentric pair on *all* points: sum of ``band^2 - e^2`` over ``|e| < band``.

    ``e`` is the distance of a point to the nearer of the two circles. Computed on the same points
    for every hypothesis (no gate, which depends on the hypothesis), so pairs are comparable.
    """
    d = np.hypot(pts[:, 0] - fit.h_px, pts[:, 1] - fit.k_px)
    e = np.minimum(np.abs(d - fit.r_px), np.abs(d - fit.R_px))
    return float(np.sum(np.maximum(band_px * band_px - e * e, 0.0)))


def _best_concentric_pair(pts: np.ndarray, pol: np.ndarray, fit, gated: np.ndarray, c: InspectionConfig):
    """Re-fit from the two neighbouring local minima of a half-ring fit and keep the best-supported pair.

    The seed comes from one polarity, which for a hole moving across the sensor lies on the
    *trailing* half of both rings only. Half rings do not fix the centre along their axis: a centre
    moved by ``(R - r) / 2`` along it, with both radii larger by as much, puts the inner circle on the
    *outer* edge's opposite (leading) arc and the outer circle on texture beyond it, and the gated
    fit settles there (hole A-G01-L of the seed-0 sweep of workpiece A: centroid 4 px off, both
    radii +5 px, depth +0.075 mm, a fit as tight as a good one). The fit is therefore restarted
    with the centre moved by ``+-(R - r) / 2`` along the axis from the centre to the seed polarity's
    mean point (both radii moved to keep that side's arcs in place), and the pair with the largest
    support on all points (:func:`_pair_support`) is kept. A runner-up with at least
    ``ambiguous_support_ratio`` of that support sets ``HoleResult`` flag ``"ambiguous_circles"``.
    """
    sel = pol == (np.sign(c.seed_polarity) or 1)
    h0, k0, sep = fit.h_px, fit.k_px, fit.R_px - fit.r_px
    axes = []
    if sel.sum() >= c.min_fit_events:
        u = pts[sel].mean(axis=0) - np.array([h0, k0])
        nu = float(np.hypot(u[0], u[1]))
        if nu > 0.1 * sep:
            axes.append(u / nu)
    if not axes:  # full rings of that polarity: no preferred axis, try both image axes
        axes = [np.array([1.0, 0.0]), np.array([0.0, 1.0])]
    cands = [(fit, gated, _pair_support(pts, fit, c.support_band_px))]
    for u in axes:
        for s in (0.5 * sep, -0.5 * sep):
            init = np.array([fit.r_px - s, fit.R_px - s, h0 + s * u[0], k0 + s * u[1]])
            if init[0] <= c.bore_gate_px:
                continue
            f, g = _final_fit(pts, pol, init, c)
            if not (f.converged and f.R_px - f.r_px >= c.min_edge_separation_px and f.r_px > 0):
                continue
            cands.append((f, g, _pair_support(pts, f, c.support_band_px)))
    cands.sort(key=lambda t: -t[2])
    best = cands[0][0]
    ambiguous = any(
        s >= c.ambiguous_support_ratio * cands[0][2]
        and max(abs(f.h_px - best.h_px), abs(f.k_px - best.k_px)) > c.support_band_px
        for f, _, s in cands[1:]
    )
    return best, cands[0][1], ambiguous


def _cluster_extent_px(points_px: np.ndarray, center_px) -> float:
    """Largest distance of a candidate's points from its cluster centre, px (0 without points)."""
    if points_px.shape[0] == 0:
        return 0.0
    return float(np.max(np.hypot(points_px[:, 0] - center_px[0], points_px[:, 1] - center_px[1])))


def _radius_outside_cluster(radius_px: float, extent_px: float, c: InspectionConfig) -> bool:
    """A fitted radius the cluster cannot hold.

    A hole whose whole edge lies in a cluster lies within the cluster's extent ``e`` of its centre, so
    its radius is at most ``e`` (and the detector keeps only clusters within ``max_hole_radius_px``).
    A larger fit is a circle through a short, nearly straight arc (texture, a fragment), not a hole:
    tolerance ``support_band_px`` for the edge noise.
    """
    limit = min(extent_px, c.max_hole_radius_px) + c.support_band_px
    return not (math.isfinite(radius_px) and radius_px <= limit)


def unmeasured_result(
    cand: HoleCandidate,
    flags: Sequence[str],
    center_px: tuple[float, float] | None = None,
    n_events: int | None = None,
    **known: float,
) -> HoleResult:
    """A candidate's result with nothing measured: its identity and times, NaN dimensions, ``fit_ok=False``.

    The one builder of such results (too few events, a fit the cluster rejects, a fitter that raised), so
    that every unmeasured hole is published, stored and judged (``unknown``) the same way, never with a
    zero that reads as a dimension.

    Parameters
    ----------
    cand : HoleCandidate
        The candidate: hole number, times, batches, distance to the principal point, end reason.
    flags : sequence of str
        Quality flags saying why nothing was measured.
    center_px : (float, float), optional
        Where the hole is, px (a fit's centre); default the candidate's seed centre.
    n_events : int, optional
        Events the measurement had, default all the candidate's points.
    **known : float
        Other fields already known (e.g. ``standoff_measured_mm``).
    """
    nan = math.nan
    return HoleResult(
        is_countersink=False,
        center_px=tuple(float(v) for v in (cand.center0_px if center_px is None else center_px)),
        r_px=nan,
        R_px=nan,
        r_mm=nan,
        R_mm=nan,
        depth_mm=nan,
        depth_paper_mm=nan,
        residual_rms_px=nan,
        inlier_ratio=nan,
        n_events=int(cand.points_px.shape[0] if n_events is None else n_events),
        edge_coverage_inner=nan,
        edge_coverage_outer=nan,
        n_inner=0,
        n_outer=0,
        param_std_px=(nan,) * 4,
        fit_ok=False,
        flags=tuple(flags),
        **_identity(cand),
        **known,
    )


def _identity(cand: HoleCandidate) -> dict:
    """The fields of a result that come from the candidate, whatever the fit did."""
    return dict(
        hole_number=int(cand.hole_number),
        t_ref_us=int(cand.t_ref_us),
        t_closest_us=float(cand.t_closest_us),
        n_batches=int(cand.n_batches),
        n_fit_batches=int(cand.n_fit_batches),
        t_window_us=tuple(int(t) for t in cand.t_window_us),
        distance_to_principal_px=float(cand.distance_to_principal_px),
        end_reason=str(cand.end_reason),
    )


def _outside_cluster(cand: HoleCandidate, center_px: tuple[float, float], n: int, flags: list) -> HoleResult:
    """A fit that :func:`_radius_outside_cluster` rejects: kept with its centre and the flag, not a measurement."""
    flags.append(QualityFlag.RADIUS_OUTSIDE_CLUSTER)
    return unmeasured_result(cand, flags, center_px=(float(center_px[0]), float(center_px[1])), n_events=n)


def _edge_half_width_px(c: InspectionConfig) -> float:
    """Half the width of a warped edge (``min_edge_separation_px`` is that width, see
    :func:`countersink.scales.pixel_scales`), px."""
    return 0.5 * float(c.min_edge_separation_px)


def _two_edges_present(points_px: np.ndarray, polarity: np.ndarray, fit, c: InspectionConfig) -> bool:
    """Two resolved edges, and both circles show an edge (:func:`countersink.edge_test.edge_evidence`) at the
    stated false-call rate ``edge_false_call_rate``.

    The inner circle is tested on the ``seed_polarity`` events (ON) alone, on both flanks: a through bore is the
    darkest thing in view, so its edge fires ON events where the bore's trailing side passes, while the bore's
    slow OFF events fill its interior and would otherwise let a circle inside a plain hole's bore pass for a
    second edge. The outer circle (panel to cone wall: either sign of contrast) is tested on all events.
    """
    if not (fit.R_px - fit.r_px >= c.min_edge_separation_px and fit.r_px > 0 and fit.R_px <= c.max_edge_radius_px):
        return False
    h = _edge_half_width_px(c)
    centre = (fit.h_px, fit.k_px)
    one_polarity = bool(c.seed_polarity)
    inner_pts = points_px[polarity == np.sign(c.seed_polarity)] if one_polarity else points_px
    alpha = c.edge_false_call_rate
    inner = edge_evidence(
        inner_pts, centre, fit.r_px, h, other_radii_px=(fit.R_px,), inward=one_polarity, false_call_rate=alpha
    )
    outer = edge_evidence(points_px, centre, fit.R_px, h, other_radii_px=(fit.r_px,), false_call_rate=alpha)
    return inner.present and outer.present


def track_offsets_px(cand: HoleCandidate) -> tuple[float, float]:
    """Where a hole was fitted against its track: ``(along, lateral)``, px.

    ``along`` is how far along its track the fit instant lies from the hole's closest approach to the principal
    point, ``|u| |t_ref - t_closest|`` (0 when the track passed its closest approach; large when the sweep's end
    cut it and the fit was clamped to where it was last seen); ``lateral`` is the closest approach's distance from
    the principal point (the track's offset: a sweep line beside the row of holes), from the fit position's
    distance ``d``: the track is the constant-flow line through it, so ``d^2 = along^2 + lateral^2``. Without the
    flow (a sender that did not carry it), or with a zero flow (the camera at rest: no track, so no direction to
    split along), the whole distance counts as ``along``: the former disc about the principal point.

    Parameters
    ----------
    cand : HoleCandidate
        ``distance_to_principal_px``, ``t_ref_us``, ``t_closest_us`` and ``flow_px_s`` are used.

    Returns
    -------
    (float, float)
        Distances in the image, px.
    """
    dist = float(cand.distance_to_principal_px)
    if cand.flow_px_s is None or math.hypot(*cand.flow_px_s) == 0.0:
        return dist, 0.0
    along = math.hypot(*cand.flow_px_s) * abs(float(cand.t_ref_us) - float(cand.t_closest_us)) / 1e6
    along = min(along, dist)  # the fit instant is rounded to 1 us: never more than the whole distance
    return along, math.sqrt(max(dist * dist - along * along, 0.0))


def _off_track(cand: HoleCandidate, c: InspectionConfig) -> bool:
    """The hole passed the principal point farther than the merge window's half-width: its standoff and its tilt
    are not measured (their studies, docs/standoff.md, covered only holes within the window of the axis)."""
    return track_offsets_px(cand)[1] > c.max_fit_distance_px


def _measured_standoff(
    cand: HoleCandidate, edges: tuple, two_edges: bool, standoff_mm: float, c: InspectionConfig, flags: list
) -> StandoffEstimate:
    """The standoff at this hole from its surface edge (``edges``: centre, outer and inner radius, px), with the
    flag ``"standoff_mismatch"`` when it is farther than the configured tolerance from the commanded one.

    Not measured off the axis (``"off_axis"``): such a hole's events come from the end of its track, a few
    batches cut by the sensor's edge or the sweep's start (on three development sweeps 2 such holes of 15 were over 5 of
    their stated u off, against 2.6 % of the on-axis holes beyond 2.09 u). Nor off the track (:func:`_off_track`:
    measured at the right instant, but on a track farther from the principal point than the merge window, where the
    standoff's flow-scale measurement was never studied): the commanded standoff is used there.
    """
    h, k, big_r, r = edges
    if not c.measure_standoff:
        return StandoffEstimate(math.nan, math.nan, math.nan, math.nan, 0, "not asked for")
    if QualityFlag.OFF_AXIS in flags:
        return StandoffEstimate(math.nan, math.nan, math.nan, math.nan, 0, "off axis")
    if _off_track(cand, c):
        return StandoffEstimate(math.nan, math.nan, math.nan, math.nan, 0, "off the track")
    so = standoff_at_hole(
        cand.points_px,
        cand.dt_s,
        cand.flow_px_s,
        (h, k),
        big_r,
        r if two_edges else None,
        standoff_mm,
        edge_width_px=float(c.min_edge_separation_px),
        standoff_u_mm=c.standoff_u_mm,
    )
    if so.ok and abs(so.standoff_mm - standoff_mm) > c.standoff_mismatch_tolerance_mm:
        flags.append(QualityFlag.STANDOFF_MISMATCH)
    return so


def _measured_standoff_is_used(u_standoff_mm: float, c: InspectionConfig) -> bool:
    """The measured standoff is the better known one: a finite uncertainty below the commanded one's (a failed
    measurement's is NaN). The one rule for the dimensions (:func:`_standoff_used`) and the calibrated budget
    (:func:`calibration_replaced_mm`)."""
    return math.isfinite(u_standoff_mm) and u_standoff_mm < c.standoff_u_mm


def _standoff_used(so: StandoffEstimate, standoff_mm: float, c: InspectionConfig) -> float:
    """The measured standoff where it is the better known one (smaller uncertainty), else the commanded one, mm."""
    return so.standoff_mm if so.ok and _measured_standoff_is_used(so.u_standoff_mm, c) else standoff_mm


def rig_budget_inputs(camera: CameraIntrinsics, config: InspectionConfig, through_diameter_mm: float) -> BudgetInputs:
    """The budget's inputs other than the fit, from what the rig files state (the defaults where they say nothing).

    Parameters
    ----------
    camera : CameraIntrinsics
        ``u_focal_px`` and ``u_pixel_pitch_um`` (the camera file's, :mod:`countersink.camera`), as relative
        uncertainties of ``F`` and ``p`` (the budget's ``focal_rel_std``, ``pitch_rel_std``).
    config : InspectionConfig
        ``standoff_u_mm`` (the commanded standoff's) and the angle tolerance of this hole's size
        (:meth:`InspectionConfig.angle_tolerance_deg_for`, from the workpiece file).
    through_diameter_mm : float
        The countersink's measured bore diameter, mm (``2 r_mm``): which size's tolerance applies.

    Returns
    -------
    BudgetInputs
        Each input not stated left at its documented default (:mod:`countersink.uncertainty`).
    """
    stated: dict[str, float] = {"standoff_std_mm": config.standoff_u_mm}
    if camera.u_focal_px is not None:
        stated["focal_rel_std"] = camera.u_focal_px / camera.focal_px
    if camera.u_pixel_pitch_um is not None:
        stated["pitch_rel_std"] = camera.u_pixel_pitch_um / camera.pixel_pitch_um
    tol = config.angle_tolerance_deg_for(through_diameter_mm)
    if tol is not None:
        stated["angle_tolerance_deg"] = tol
    return BudgetInputs(**stated)


def calibration_replaced_mm(
    result: HoleResult, camera: CameraIntrinsics, standoff_mm: float, config: InspectionConfig
) -> dict[str, float]:
    """The components of a result's depth budget that a rig calibration measured, mm (pure).

    A calibration (:mod:`countersink.calibration`) measures the rig's standoff, focal length and pixel pitch
    errors together, as its depth offset and scale: their terms in the hole's budget are replaced by the
    calibration's uncertainty, not counted twice (:func:`countersink.calibration.apply_calibration`). The terms
    are recomputed from the result's radii with the inputs :func:`measure_candidate` used (the rig files',
    :func:`rig_budget_inputs`); a standoff measured at the hole from its own events (used when better known than
    the commanded one) is that hole's, not the rig's, and its term stays.

    Parameters
    ----------
    result : HoleResult
        As :func:`measure_candidate` returned it.
    camera : CameraIntrinsics
    standoff_mm : float
        The standoff the measurement was given (the calibrated one, ``Calibration.standoff_mm``), mm.
    config : InspectionConfig
        The configuration it was measured with.

    Returns
    -------
    dict of str to float
        Component name to its contribution, mm; empty for a result without a finite two-edge depth budget.
    """
    if not (result.is_countersink and math.isfinite(result.u_depth_mm) and result.R_px > result.r_px > 0):
        return {}
    measured = _measured_standoff_is_used(result.u_standoff_mm, config)
    return calibrated_components_mm(
        result.r_px,
        result.R_px,
        focal_px=camera.focal_px,
        standoff_mm=result.standoff_measured_mm if measured else standoff_mm,
        angle_deg=config.angle_deg,
        perspective=config.perspective_depth,
        inputs=rig_budget_inputs(camera, config, 2.0 * result.r_mm),
        standoff_commanded=not measured,
    )


def parallax_corrected(
    cand: HoleCandidate, first: HoleResult, camera: CameraIntrinsics, standoff_mm: float
) -> HoleCandidate:
    """The candidate with its bore's points moved to where a bore concentric with the rim in the image would put them.

    The two edges are concentric on the part, at different depths: the rim at the standoff ``Z``, the bore's edge at
    ``Z + Z'``. Projected, the bore's centre lies nearer the principal point ``p`` than the rim's ``c``, at
    ``p + (c - p) Z / (Z + Z')``, i.e. displaced by ``(c - p) Z' / (Z + Z')`` (0.78 px for a 0.8 mm deep countersink
    9 mm beside the axis at 90 mm). Scaling the bore's points about ``p`` by ``(Z + Z') / Z`` (taking them to the
    panel at their own depth, as :mod:`countersink.perpendicularity` and :mod:`countersink.standoff` do) would also
    scale their radius, which the perspective depth already reads at ``Z + Z'``; moving them by that displacement
    alone makes the two circles concentric and keeps the image radius the depth formula expects.

    Parameters
    ----------
    cand : HoleCandidate
    first : HoleResult
        A first two-edge fit of ``cand``: its centre, radii and depth ``Z'`` (px, mm). The points nearer its bore
        than its rim (distance from its centre below ``(r + R) / 2``: the bore's edge and the bore's interior, both
        at or below ``Z + Z'``) are moved.
    camera : CameraIntrinsics
    standoff_mm : float
        ``Z``, mm.

    Returns
    -------
    HoleCandidate
        ``cand`` with ``points_px`` replaced (everything else as it was).
    """
    h, k = first.center_px
    z, zp = float(standoff_mm), float(first.depth_mm)
    shift = np.array([h - camera.cx_px, k - camera.cy_px]) * (zp / (z + zp))
    pts = cand.points_px
    inner = np.hypot(pts[:, 0] - h, pts[:, 1] - k) < 0.5 * (first.r_px + first.R_px)
    return replace(cand, points_px=pts + np.where(inner[:, None], shift[None, :], 0.0))


def measure_candidate(
    cand: HoleCandidate,
    camera: CameraIntrinsics,
    standoff_mm: float,
    config: InspectionConfig | None = None,
    budget: BudgetInputs | None = None,
) -> HoleResult:
    """Fit one hole's edges and compute its dimensions (the fitter's job; pure function).

    A countersink whose track passed the principal point farther than the merge window (:func:`_off_track`: the
    sweep line beside the row) is fitted twice when ``correct_parallax`` is on: the first fit's depth sets how far
    its bore's edge is displaced against its rim by the parallax, and the points so made concentric
    (:func:`parallax_corrected`) are fitted again; that second fit is the result. On the track (within the window)
    the displacement is below 0.18 px and the hole is fitted once, as before.

    Parameters
    ----------
    cand : HoleCandidate
    camera : CameraIntrinsics
    standoff_mm : float
        Camera centre to the panel, mm.
    config : InspectionConfig, optional
    budget : BudgetInputs, optional
        Standard uncertainties of the standoff, the calibration, the angle and the edge model for the depth's
        uncertainty (:mod:`countersink.uncertainty`); when omitted, :func:`rig_budget_inputs` (what the camera
        and the workpiece files state, the documented defaults for the rest).
    """
    c = (config or InspectionConfig()).resolved(camera.focal_px, standoff_mm)
    first = _measure_once(cand, camera, standoff_mm, c, budget)
    if not (c.correct_parallax and first.is_countersink and math.isfinite(first.depth_mm) and _off_track(cand, c)):
        return first
    return _measure_once(parallax_corrected(cand, first, camera, standoff_mm), camera, standoff_mm, c, budget)


def _measure_once(
    cand: HoleCandidate,
    camera: CameraIntrinsics,
    standoff_mm: float,
    c: InspectionConfig,
    budget: BudgetInputs | None,
) -> HoleResult:
    """One fit of :func:`measure_candidate` (``c`` resolved)."""
    cam = camera
    pts, pol = cand.points_px, cand.polarity
    flags: list[QualityFlag] = []
    # off the axis: fitted away from its closest approach (a track cut by the sweep's end), or a closest approach
    # too far from the principal point (the sweep line beside the row: docs/scales.md, the off-track study)
    along, lateral = track_offsets_px(cand)
    if along > c.max_fit_distance_px or lateral > c.max_track_offset_px:
        flags.append(QualityFlag.OFF_AXIS)
    if cand.n_batches < 2:
        flags.append(QualityFlag.SINGLE_BATCH)
    nan = float("nan")
    common = _identity(cand)
    if pts.shape[0] < max(c.min_fit_events, 4):
        flags.append(QualityFlag.FEW_EVENTS)
        return unmeasured_result(cand, flags)
    info: dict = {}
    # the cluster that holds the hole: the merged points lie within this distance of the cluster centre
    extent = _cluster_extent_px(cand.points_px, cand.center0_px)
    gate = pair_gate(cam, standoff_mm, c)
    fit, pts = _fit_two_circles(pts, pol, tuple(cand.center0_px), c, info, gate)
    n = pts.shape[0]
    fit_edges = (fit.h_px, fit.k_px, fit.R_px, fit.r_px)  # the event ridges, before any edge-model correction
    if c.edge_decision == "fractions":  # the former thresholds, kept as the reference the test is compared with
        two_edges = (
            fit.R_px - fit.r_px >= c.min_edge_separation_px
            and min(fit.n_inner, fit.n_outer) >= c.min_edge_fraction * n
            and min(fit.edge_coverage_inner, fit.edge_coverage_outer) >= c.min_edge_coverage
        )
    else:
        two_edges = _two_edges_present(cand.points_px, cand.polarity, fit, c)
    if two_edges and c.edge_correction:
        from countersink.edge_model import corrected_radii

        radii = corrected_radii(pts, cand.points_px, cand.polarity, (fit.r_px, fit.R_px, fit.h_px, fit.k_px))
        if radii is not None and radii[1] > radii[0] > 0:
            fit = replace(fit, r_px=radii[0], R_px=radii[1])
        else:
            flags.append(QualityFlag.EDGE_MODEL_FAILED)
    if two_edges and _radius_outside_cluster(fit.R_px, extent, c):
        return _outside_cluster(cand, (fit.h_px, fit.k_px), n, flags)
    if two_edges:
        so = _measured_standoff(cand, fit_edges, True, standoff_mm, c, flags)
        common.update(standoff_measured_mm=so.standoff_mm, u_standoff_mm=so.u_standoff_mm)
        z_used = _standoff_used(so, standoff_mm, c)  # the dimensions, the tilt and the budget all use it
        de = estimate_depth(
            fit.r_px,
            fit.R_px,
            focal_px=cam.focal_px,
            standoff_mm=z_used,
            angle_deg=c.angle_deg,
            perspective=c.perspective_depth,
        )
        if c.measure_tilt and not _off_track(cand, c):  # the tilt's study covered on-track holes only
            tilt = measure_axis_tilt(
                cand.points_px,
                cand.polarity,
                cand.dt_s,
                cand.flow_px_s,
                fit_edges[:2],
                fit_edges[3],
                fit_edges[2],
                focal_px=cam.focal_px,
                principal_point_px=(cam.cx_px, cam.cy_px),
                standoff_mm=z_used,
                commanded_standoff_mm=standoff_mm,
                depth_mm=de.depth_mm,
                inner_radius_mm=de.r_mm,
                outer_radius_mm=de.R_mm,
                angle_deg=c.angle_deg,
                edge_width_px=float(c.min_edge_separation_px),
                inner_polarity=c.seed_polarity,
                sweep_bias_mm=c.tilt_sweep_bias_mm,
                u_sweep_bias_mm=c.u_tilt_sweep_bias_mm,
                offset_scatter_mm=c.tilt_offset_scatter_mm,
                calibrated_speeds_mm_s=(
                    None
                    if c.tilt_calibrated_speeds_m_s is None
                    else tuple(1e3 * x for x in c.tilt_calibrated_speeds_m_s)
                ),
            )
            if tilt.reason == OUTSIDE_CALIBRATED_SPEEDS:
                flags.append(QualityFlag.OUTSIDE_CALIBRATED_SPEEDS)
            common.update(
                axis_tilt_deg=tilt.tilt_deg, u_axis_tilt_deg=tilt.u_tilt_deg, axis_tilt_azimuth_deg=tilt.azimuth_deg
            )
        if not fit.converged:
            flags.append(QualityFlag.NOT_CONVERGED)
        if info.get("ambiguous"):
            flags.append(QualityFlag.AMBIGUOUS_CIRCLES)
        if info.get("implausible"):
            # the drawing's bore with a rim width no size allows, no other pair of edges fitting, on a fit otherwise
            # clean (on the axis, unambiguous, converged): a real depth defect, judged on its depth (a fail: the rim
            # width is outside the tolerance's by more than the margin); else another circle may have been taken for
            # an edge: unreliable (docs/scales.md, the pair gate)
            defect = info["bore_admitted"] and not UNRELIABLE_FLAGS & set(flags)
            flags.append(QualityFlag.OUT_OF_PLAUSIBLE_SIZE if defect else QualityFlag.IMPLAUSIBLE_PAIR)
        # the standoff's uncertainty is that of the standoff the dimensions used: the measured one's, or the
        # commanded one's (InspectionConfig.standoff_u_mm, unless the caller's budget states it); the camera's
        # and the workpiece's stated uncertainties where the rig files give them (rig_budget_inputs)
        inputs = budget or rig_budget_inputs(cam, c, 2.0 * de.r_mm)
        if z_used != standoff_mm:
            inputs = replace(inputs, standoff_std_mm=so.u_standoff_mm)
        u_d, big_u_d = hole_uncertainty_mm(
            fit.r_px,
            fit.R_px,
            fit.param_std_px,
            fit.cov_rR_px2,
            focal_px=cam.focal_px,
            standoff_mm=z_used,
            angle_deg=c.angle_deg,
            perspective=c.perspective_depth,
            inputs=inputs,
            # the sensor lag term: the image speed of the sweep (none known: a static scene)
            image_speed_px_s=math.hypot(*cand.flow_px_s) if cand.flow_px_s is not None else 0.0,
        )
        return HoleResult(
            is_countersink=True,
            center_px=(fit.h_px, fit.k_px),
            r_px=fit.r_px,
            R_px=fit.R_px,
            r_mm=de.r_mm,
            R_mm=de.R_mm,
            depth_mm=de.depth_mm,
            depth_paper_mm=de.depth_paper_mm,
            residual_rms_px=fit.residual_rms_px,
            inlier_ratio=fit.inlier_ratio,
            n_events=n,
            edge_coverage_inner=fit.edge_coverage_inner,
            edge_coverage_outer=fit.edge_coverage_outer,
            n_inner=fit.n_inner,
            n_outer=fit.n_outer,
            param_std_px=tuple(fit.param_std_px),
            fit_ok=bool(fit.converged),
            flags=tuple(flags),
            u_depth_mm=u_d,
            U_depth_mm=big_u_d,
            **common,
        )
    # One edge: a plain (pilot) hole. Fit the outermost edge with a single circle started
    # at the concentric fit's outer circle.
    cf = fit_circle(pts, loss=c.loss, residual=c.residual, delta=c.delta, init=(fit.R_px, fit.h_px, fit.k_px))
    if _radius_outside_cluster(cf.R_px, extent, c):
        return _outside_cluster(cand, (cf.h_px, cf.k_px), n, flags)
    if not cf.converged:
        flags.append(QualityFlag.NOT_CONVERGED)
    if cf.edge_coverage < c.min_edge_coverage:
        flags.append(QualityFlag.LOW_COVERAGE)
    so = _measured_standoff(cand, (cf.h_px, cf.k_px, cf.R_px, None), False, standoff_mm, c, flags)
    common.update(standoff_measured_mm=so.standoff_mm, u_standoff_mm=so.u_standoff_mm)
    big_r_mm = cf.R_px * _standoff_used(so, standoff_mm, c) / cam.focal_px
    sr, sh, sk = cf.param_std_px
    return HoleResult(
        is_countersink=False,
        center_px=(cf.h_px, cf.k_px),
        r_px=cf.R_px,
        R_px=cf.R_px,
        r_mm=big_r_mm,
        R_mm=big_r_mm,
        depth_mm=0.0,
        depth_paper_mm=0.0,
        residual_rms_px=cf.residual_rms_px,
        inlier_ratio=cf.inlier_ratio,
        n_events=n,
        edge_coverage_inner=nan,
        edge_coverage_outer=cf.edge_coverage,
        n_inner=0,
        n_outer=n,
        param_std_px=(sr, sr, sh, sk),
        fit_ok=bool(cf.converged),
        flags=tuple(flags),
        **common,
    )
