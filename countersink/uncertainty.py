"""Uncertainty budget of a countersink depth (GUM, JCGM 100:2008): every input, its sensitivity, ``u`` and ``U``.

Measurand
---------
The depth ``Z'`` of :func:`countersink.depth.estimate_depth`. Perspective-corrected (the default),

.. math::

    Z' = \\frac{(R - r) Z}{F t + r}, \\qquad t = \\tan(\\phi / 2),

with ``r``, ``R`` the fitted radii (px), ``Z`` the standoff (mm), ``F`` the focal length (px) and ``phi`` the
included countersink angle; the paper's formula is ``Z' = (R - r) Z / (F t)`` (``r_mm = r Z / F``).

Sensitivity coefficients (analytic partial derivatives, ``D = F t + r``)
------------------------------------------------------------------------
================  ==============================  ==========================
input             perspective-corrected           paper
================  ==============================  ==========================
``R`` (px)        ``Z / D``                       ``Z / (F t)``
``r`` (px)        ``-(Z + Z') / D``               ``-Z / (F t)``
``Z`` (mm)        ``Z' / Z``                      ``Z' / Z``
``F`` (px)        ``-Z' t / D``                   ``-Z' / F``
``phi`` (rad)     ``-Z' F (1 + t^2) / (2 D)``     ``-Z' (1 + t^2) / (2 t)``
================  ==============================  ==========================

(``dt/dphi = (1 + t^2) / 2``.) ``F = f / p`` (lens focal length over pixel pitch), so a relative
uncertainty of ``f`` or ``p`` is one of ``F``: ``u(F) = F sqrt(u_rel(f)^2 + u_rel(p)^2)``.

Components (each a standard uncertainty of the depth, mm: ``|c_i| u(x_i)``)
--------------------------------------------------------------------------
``fit``
    The M-estimator sandwich covariance of ``(r, R)`` (:class:`countersink.fitting.ConcentricFit`:
    ``param_std_px`` and ``cov_rR_px2``), correlated: ``u^2 = c_r^2 u_r^2 + c_R^2 u_R^2 + 2 c_r c_R u_rR``.
``standoff``
    ``u(Z)``: the commanded standoff of the robot (:data:`DEFAULT_STANDOFF_STD_MM`).
``focal_length``, ``pixel_pitch``
    Calibration of the lens and the sensor (:data:`DEFAULT_FOCAL_REL_STD`, :data:`DEFAULT_PITCH_REL_STD`).
``angle``
    The countersink angle is the drawing's nominal, the part's is within its tolerance: a tolerance ``+-a`` read
    as a rectangular distribution, ``u = a / sqrt(3)`` (GUM 4.3.7; :data:`DEFAULT_ANGLE_TOLERANCE_DEG`).
``edge_model``
    What the edge localisation leaves uncorrected: a DVS edge's events sit on its dark side by a contrast- and
    latency-dependent offset (``docs/evaluation.md``, "Edge localisation bias"; the correction is off), which
    biases ``R - r``. A standard uncertainty of ``R - r`` in px (:data:`DEFAULT_EDGE_RESIDUAL_PX`, from the
    sensitivity study in ``docs/uncertainty.md``), times ``dZ'/dR``.
``sensor_lag``
    What the sensor's speed adds (not in ``edge_model``, which was read at the paper's speeds as a constant):
    the photoreceptor is a first-order low-pass of time constant ``tau = 1 / (2 pi f_c)`` (``f_c`` its 3 dB
    bandwidth at full illumination, :data:`DEFAULT_PHOTORECEPTOR_CUTOFF_HZ`; slower in the dark), so an edge's
    events lag it by about ``w tau`` on the image, ``w = F v / Z`` the image speed (px/s). A lag common to a
    whole ring only translates it; what reaches a radius is the difference of the lags of the ring's leading and
    trailing halves (which see opposite transitions, dark-to-bright and bright-to-dark): a ring compressed along
    the sweep, radius off by ``-(delta_L - delta_T) w pi / 8`` (``docs/evaluation.md``, "Edge localisation
    bias"). Taking ``|delta_L - delta_T| <= tau``, the lit panel's time constant (the assumption, checked on the
    development sweeps in ``docs/uncertainty.md``), and nothing known of its sign, that is a rectangular distribution
    of half-width ``pi w tau / 8`` per radius (``u = pi w tau / (8 sqrt 3)``); the inner and outer rings see
    different contrasts, so independent: ``u(R - r) = sqrt 2 pi w tau / (8 sqrt 3) = 0.321 w tau``
    (:data:`LAG_FACTOR`), times ``dZ'/dR``. At the paper's 1 m/s (``w = 9877 px/s`` at F = 888.9 px, Z = 90 mm,
    ``tau = 53 us``): 0.17 px, 0.014 mm. The readout latency (a constant) is a translation and the timestamp
    jitter averages over the hundreds of events of an edge: neither enters.

The combined standard uncertainty is the root sum of squares (the inputs other than ``r`` and ``R`` are
independent); the expanded uncertainty ``U = k u`` with ``k = 2`` (about 95 % for a normal distribution).

Calibrated budget
-----------------
A rig calibration on a reference part (:mod:`countersink.calibration`) regresses certified depths on measured
ones, ``d_true = a + b d``: every error that is common to the rig's holes and proportional to the depth (the
commanded standoff ``Z``, the focal length ``F``, the pixel pitch: ``Z'`` is proportional to ``Z`` and nearly to
``1 / F``) is what ``(a, b)`` measures, and its uncertainty is now that of ``(a, b)``. So the calibrated
budget drops those components (:data:`CALIBRATED_COMPONENTS`) and adds the calibration's own,
``u^2 = b^2 (u^2 - u_standoff^2 - u_focal^2 - u_pitch^2) + u_a^2 + d^2 u_b^2 + 2 d cov_ab``
(:func:`calibrated_budget`, :func:`calibrated_uncertainty_mm`); adding ``u_cal`` on top of the full budget would
count them twice. A standoff measured at the hole from its own events is that hole's, not the rig's: its term
stays (``standoff_commanded=False`` in :func:`calibrated_components_mm`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

COVERAGE_FACTOR = 2.0
"""``k`` of ``U = k u`` (GUM 6.3: about 95 % coverage for a normal distribution)."""

DEFAULT_STANDOFF_STD_MM = 0.29
"""``u(Z)`` when the rig gives none, mm: a commanded standoff within +-0.5 mm of the true one (an industrial robot's
absolute accuracy after calibration and the hand-eye offset of the lens' optical centre, the scale issue 14 quotes:
0.5 mm at 90 mm is 0.0044 mm on a 0.8 mm depth), read as a rectangular distribution: 0.5 / sqrt(3)."""

DEFAULT_FOCAL_REL_STD = 0.002
"""Relative ``u(f)`` when the camera file gives none: 0.2 %, a checkerboard (Zhang) calibration's typical standard
error of the focal length; a lens never calibrated is only known to its nominal, a few per cent (then set it)."""

DEFAULT_PITCH_REL_STD = 1e-4
"""Relative ``u(p)`` of the pixel pitch when the camera file gives none: lithography places pixels to well under
0.1 um over a 9 um pitch; negligible against the lens, kept so the budget names it."""

DEFAULT_ANGLE_TOLERANCE_DEG = 0.5
"""Half-width of the countersink angle tolerance when the workpiece gives none, degrees: a cutter ground to
+-0.5 deg of its nominal included angle. Rectangular: ``u = 0.29 deg`` (the simulator's as-made scatter is
0.25 deg standard deviation, :class:`countersink.workpiece.ManufacturingScatter`)."""

DEFAULT_EDGE_RESIDUAL_PX = 0.15
"""Standard uncertainty of ``R - r`` left by the edge localisation model, px (sensitivity study,
``docs/uncertainty.md``: the depth bias of ``ours`` on the paper's grid up to 1 m/s, per workpiece and speed,
divided by ``dZ'/dR``: RMS 0.14 px)."""


DEFAULT_PHOTORECEPTOR_CUTOFF_HZ = 3000.0
"""Photoreceptor 3 dB bandwidth at full illumination, Hz, when the sensor's is not stated: the 3 kHz Lichtsteiner,
Posch and Delbruck (IEEE JSSC 2008) measured for the DVS pixel under bright (~1 klux) light, a lit inspection cell
(the simulator's default, :class:`countersink.simulation.dvs.DvsParameters`): ``tau = 1 / (2 pi f_c) = 53 us``."""

LAG_FACTOR = math.pi * math.sqrt(2.0) / (8.0 * math.sqrt(3.0))
"""``u(R - r) / (w tau)`` of the sensor lag (module docstring, ``sensor_lag``): the half-ring compression
``pi / 8`` per radius, rectangular (``1 / sqrt 3``), two independent radii (``sqrt 2``): 0.321."""

CALIBRATED_COMPONENTS = ("standoff", "focal_length", "pixel_pitch")
"""Components a rig calibration's depth offset and scale measure (module docstring, "Calibrated budget")."""


def sensor_lag_std_px(image_speed_px_s: float, cutoff_hz: float = DEFAULT_PHOTORECEPTOR_CUTOFF_HZ) -> float:
    """Standard uncertainty of ``R - r`` from the photoreceptor's lag at an image speed, px.

    Parameters
    ----------
    image_speed_px_s : float
        Speed of the panel's image, ``F v / Z``, px/s (>= 0).
    cutoff_hz : float
        Photoreceptor bandwidth at full illumination, Hz; 0 reads as no low-pass (no lag).

    Returns
    -------
    float
        ``LAG_FACTOR * w / (2 pi f_c)``, px.

    Raises
    ------
    ValueError
        A speed or bandwidth negative or not finite.
    """
    for name, v in (("image_speed_px_s", image_speed_px_s), ("cutoff_hz", cutoff_hz)):
        if not (math.isfinite(v) and v >= 0):
            raise ValueError(f"sensor_lag_std_px: {name} must be finite and >= 0, got {v!r}")
    if cutoff_hz == 0.0:
        return 0.0
    return LAG_FACTOR * image_speed_px_s / (2.0 * math.pi * cutoff_hz)


@dataclass(frozen=True)
class BudgetInputs:
    """Standard uncertainties of the inputs other than the fit (all optional: documented defaults).

    Attributes
    ----------
    standoff_std_mm : float
        ``u(Z)``, mm.
    focal_rel_std : float
        ``u(f) / f`` of the lens focal length (dimensionless).
    pitch_rel_std : float
        ``u(p) / p`` of the pixel pitch (dimensionless).
    angle_tolerance_deg : float
        Half-width ``a`` of the countersink angle tolerance, degrees (rectangular: ``u = a / sqrt(3)``).
    edge_residual_px : float
        Standard uncertainty of ``R - r`` from the edge localisation model, px.
    photoreceptor_cutoff_hz : float
        The photoreceptor bandwidth the ``sensor_lag`` term takes, Hz (0: none): by default the sensor's at full
        illumination (the lit panel's); at a hole whose radiance was measured, the bandwidth at its edges'
        measured intensities (:func:`countersink.radiance.lag_cutoff_hz`, from an intensity frame of the sweep).
    coverage_factor : float
        ``k`` of ``U = k u``.
    """

    standoff_std_mm: float = DEFAULT_STANDOFF_STD_MM
    focal_rel_std: float = DEFAULT_FOCAL_REL_STD
    pitch_rel_std: float = DEFAULT_PITCH_REL_STD
    angle_tolerance_deg: float = DEFAULT_ANGLE_TOLERANCE_DEG
    edge_residual_px: float = DEFAULT_EDGE_RESIDUAL_PX
    photoreceptor_cutoff_hz: float = DEFAULT_PHOTORECEPTOR_CUTOFF_HZ
    coverage_factor: float = COVERAGE_FACTOR

    def __post_init__(self) -> None:
        for name in (
            "standoff_std_mm",
            "focal_rel_std",
            "pitch_rel_std",
            "angle_tolerance_deg",
            "edge_residual_px",
            "photoreceptor_cutoff_hz",
        ):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ValueError(f"BudgetInputs.{name} must be a finite number >= 0, got {v!r}")
        if not (math.isfinite(self.coverage_factor) and self.coverage_factor > 0):
            raise ValueError(f"BudgetInputs.coverage_factor must be > 0, got {self.coverage_factor!r}")


@dataclass(frozen=True)
class DepthBudget:
    """The budget of one depth.

    Attributes
    ----------
    depth_mm : float
        The measurand, mm.
    components_mm : dict of str to float
        Each input's contribution ``|c_i| u(x_i)`` (``fit``: the correlated pair r, R), mm.
    sensitivities : dict of str to float
        ``dZ'/dx_i`` in mm per unit of the input (``r_px``, ``R_px``: mm/px; ``standoff``: mm/mm; ``focal_px``:
        mm/px; ``angle_rad``: mm/rad).
    u_depth_mm : float
        Combined standard uncertainty, mm.
    U_depth_mm : float
        Expanded uncertainty ``k u``, mm.
    coverage_factor : float
        ``k``.
    """

    depth_mm: float
    components_mm: dict[str, float]
    sensitivities: dict[str, float]
    u_depth_mm: float
    U_depth_mm: float
    coverage_factor: float


def depth_sensitivities(
    r_px: float, R_px: float, *, focal_px: float, standoff_mm: float, angle_deg: float, perspective: bool = True
) -> dict[str, float]:
    """Analytic partial derivatives of the depth (module docstring's table).

    Parameters
    ----------
    r_px, R_px : float
        Fitted radii, px.
    focal_px : float
        Focal length ``F``, px.
    standoff_mm : float
        Standoff ``Z``, mm.
    angle_deg : float
        Included countersink angle ``phi``, degrees.
    perspective : bool
        Perspective-corrected depth (default) or the paper's formula.

    Returns
    -------
    dict
        ``depth_mm`` and the derivatives ``r_px``, ``R_px`` (mm/px), ``standoff`` (mm/mm), ``focal_px`` (mm/px),
        ``angle_rad`` (mm/rad).
    """
    for name, v in (("r_px", r_px), ("R_px", R_px), ("focal_px", focal_px), ("standoff_mm", standoff_mm)):
        if not (math.isfinite(v) and v > 0):
            raise ValueError(f"depth_sensitivities: {name} must be finite and > 0, got {v!r}")
    if not 0.0 < angle_deg < 180.0:
        raise ValueError(f"depth_sensitivities: angle_deg must lie in (0, 180), got {angle_deg!r}")
    t = math.tan(math.radians(angle_deg) / 2.0)
    dt = 0.5 * (1.0 + t * t)
    z, f = standoff_mm, focal_px
    if perspective:
        den = f * t + r_px
        d = (R_px - r_px) * z / den
        return {
            "depth_mm": d,
            "R_px": z / den,
            "r_px": -(z + d) / den,
            "standoff": d / z,
            "focal_px": -d * t / den,
            "angle_rad": -d * f * dt / den,
        }
    d = (R_px - r_px) * z / (f * t)
    return {
        "depth_mm": d,
        "R_px": z / (f * t),
        "r_px": -z / (f * t),
        "standoff": d / z,
        "focal_px": -d / f,
        "angle_rad": -d * dt / t,
    }


def depth_budget(
    r_px: float,
    R_px: float,
    *,
    std_r_px: float,
    std_R_px: float,
    cov_rR_px2: float,
    focal_px: float,
    standoff_mm: float,
    angle_deg: float,
    perspective: bool = True,
    inputs: BudgetInputs | None = None,
    image_speed_px_s: float = 0.0,
) -> DepthBudget:
    """GUM budget of one depth: each input's contribution, ``u_depth_mm`` and ``U_depth_mm`` (pure).

    Parameters
    ----------
    r_px, R_px : float
        Fitted inner and outer radius, px.
    std_r_px, std_R_px : float
        Their standard errors from the fit (sandwich), px.
    cov_rR_px2 : float
        Their covariance, px^2 (NaN is read as 0: uncorrelated, with the correlation bounded by |rho| <= 1
        through ``std_r_px * std_R_px``).
    focal_px : float
        Focal length, px.
    standoff_mm : float
        Standoff used for the depth, mm.
    angle_deg : float
        Nominal included countersink angle, degrees.
    perspective : bool
        Which depth formula the measurement used.
    inputs : BudgetInputs, optional
        The other inputs' uncertainties; defaults documented on :class:`BudgetInputs`.
    image_speed_px_s : float
        Speed of the panel's image during the hole's events, ``F v / Z``, px/s: the ``sensor_lag`` term (0, the
        default, is a static scene: no lag term; the fitter passes the sweep's).

    Returns
    -------
    DepthBudget

    Raises
    ------
    ValueError
        A radius, the focal length or the standoff not positive and finite, an angle outside (0, 180) deg, a
        fit standard error negative or not finite, or an image speed negative or not finite.
    """
    b = inputs or BudgetInputs()
    for name, v in (("std_r_px", std_r_px), ("std_R_px", std_R_px)):
        if not (math.isfinite(v) and v >= 0):
            raise ValueError(f"depth_budget: {name} must be finite and >= 0, got {v!r}")
    s = depth_sensitivities(
        r_px, R_px, focal_px=focal_px, standoff_mm=standoff_mm, angle_deg=angle_deg, perspective=perspective
    )
    cov = 0.0 if not math.isfinite(cov_rR_px2) else max(-std_r_px * std_R_px, min(cov_rR_px2, std_r_px * std_R_px))
    var_fit = (s["r_px"] * std_r_px) ** 2 + (s["R_px"] * std_R_px) ** 2 + 2.0 * s["r_px"] * s["R_px"] * cov
    comp = {
        "fit": math.sqrt(max(var_fit, 0.0)),
        "standoff": abs(s["standoff"]) * b.standoff_std_mm,
        "focal_length": abs(s["focal_px"]) * focal_px * b.focal_rel_std,
        "pixel_pitch": abs(s["focal_px"]) * focal_px * b.pitch_rel_std,
        "angle": abs(s["angle_rad"]) * math.radians(b.angle_tolerance_deg) / math.sqrt(3.0),
        "edge_model": abs(s["R_px"]) * b.edge_residual_px,
        "sensor_lag": abs(s["R_px"]) * sensor_lag_std_px(image_speed_px_s, b.photoreceptor_cutoff_hz),
    }
    u = math.sqrt(sum(v * v for v in comp.values()))
    return DepthBudget(
        s["depth_mm"],
        comp,
        {k: v for k, v in s.items() if k != "depth_mm"},
        u,
        b.coverage_factor * u,
        b.coverage_factor,
    )


def hole_uncertainty_mm(
    r_px: float, R_px: float, param_std_px: tuple[float, ...], cov_rR_px2: float, **geometry: Any
) -> tuple[float, float]:
    """``(u_depth_mm, U_depth_mm)`` of a measured countersink, NaN when the budget cannot be formed.

    A measurement whose fit gave no standard errors (a singular covariance: NaN) or whose radii are not a
    countersink (``R <= r``) has no uncertainty; it is reported as NaN (never 0, which would read as exact).

    Parameters
    ----------
    r_px, R_px : float
        Fitted radii, px.
    param_std_px : tuple of float
        Standard errors of ``(r, R, h, k)``, px.
    cov_rR_px2 : float
        Covariance of ``r`` and ``R``, px^2.
    **geometry
        ``focal_px``, ``standoff_mm``, ``angle_deg`` and optionally ``perspective``, ``inputs`` and
        ``image_speed_px_s``, as :func:`depth_budget`.

    Returns
    -------
    (float, float)
        Standard and expanded (``k = inputs.coverage_factor``) uncertainty of the depth, mm.
    """
    nan = float("nan")
    std_r, std_big_r = float(param_std_px[0]), float(param_std_px[1])
    vals = (r_px, R_px, std_r, std_big_r)
    if not all(math.isfinite(v) for v in vals) or not R_px > r_px > 0:
        return nan, nan
    bud = depth_budget(r_px, R_px, std_r_px=std_r, std_R_px=std_big_r, cov_rR_px2=cov_rR_px2, **geometry)
    return bud.u_depth_mm, bud.U_depth_mm


def calibrated_uncertainty_mm(
    u_depth_mm: float,
    replaced_mm: Mapping[str, float],
    *,
    scale: float,
    u_correction_mm: float,
    coverage_factor: float = COVERAGE_FACTOR,
) -> tuple[float, float]:
    """``(u, U)`` of a calibrated depth ``a + b d`` from the hole's budget, without counting a term twice (pure).

    ``u^2 = b^2 (u_depth^2 - sum(replaced^2)) + u_correction^2`` (module docstring, "Calibrated budget").

    Parameters
    ----------
    u_depth_mm : float
        The hole's combined standard uncertainty before the calibration, mm.
    replaced_mm : mapping of str to float
        The components of ``u_depth_mm`` the calibration measured (:func:`calibrated_components_mm`), mm; empty:
        none (the calibration's uncertainty is then added on top).
    scale : float
        The calibration's depth scale ``b``.
    u_correction_mm : float
        Standard uncertainty of ``a + b d`` from the calibration alone at this depth, mm
        (:meth:`countersink.calibration.DepthCorrection.u_correction_mm`).
    coverage_factor : float
        ``k`` of ``U = k u``.

    Returns
    -------
    (float, float)
        Standard and expanded uncertainty of the calibrated depth, mm (NaN when ``u_depth_mm`` is NaN).

    Raises
    ------
    ValueError
        A replaced component negative or not finite, or larger in quadrature than ``u_depth_mm`` (they are not
        this budget's components), or ``u_correction_mm`` negative or not finite.
    """
    if not (math.isfinite(u_correction_mm) and u_correction_mm >= 0):
        raise ValueError(f"calibrated_uncertainty_mm: u_correction_mm must be finite and >= 0, got {u_correction_mm!r}")
    for name, v in replaced_mm.items():
        if not (math.isfinite(v) and v >= 0):
            raise ValueError(
                f"calibrated_uncertainty_mm: replaced component {name!r} must be finite and >= 0, got {v!r}"
            )
    if not math.isfinite(u_depth_mm):
        return float("nan"), float("nan")
    rest = u_depth_mm**2 - sum(v * v for v in replaced_mm.values())
    if rest < -1e-12 * max(u_depth_mm**2, 1e-30):
        raise ValueError(
            f"calibrated_uncertainty_mm: the replaced components {dict(replaced_mm)} exceed u_depth_mm = "
            f"{u_depth_mm!r} (they are not components of this budget)"
        )
    u = math.sqrt(scale * scale * max(rest, 0.0) + u_correction_mm**2)
    return u, coverage_factor * u


def calibrated_components_mm(
    r_px: float, R_px: float, *, standoff_commanded: bool = True, **geometry: Any
) -> dict[str, float]:
    """The components of a hole's budget that a rig calibration replaces, mm (pure).

    They depend on the radii and the geometry only (not on the fit's covariance or the image speed), so a caller
    that holds a result's ``r_px``, ``R_px`` and the inputs the budget used gets them back exactly.

    Parameters
    ----------
    r_px, R_px : float
        Fitted radii, px.
    standoff_commanded : bool
        The depth used the rig's (commanded) standoff, which the calibration measured; False for a standoff
        measured at the hole from its own events, whose term is that hole's and stays.
    **geometry
        ``focal_px``, ``standoff_mm`` (the standoff the depth used), ``angle_deg`` and optionally
        ``perspective`` and ``inputs``, as :func:`depth_budget`.

    Returns
    -------
    dict of str to float
        The replaced components (:data:`CALIBRATED_COMPONENTS`, less ``standoff`` when not commanded), mm.
    """
    b = depth_budget(r_px, R_px, std_r_px=0.0, std_R_px=0.0, cov_rR_px2=0.0, **geometry)
    return {k: b.components_mm[k] for k in CALIBRATED_COMPONENTS if standoff_commanded or k != "standoff"}


def calibrated_budget(
    budget: DepthBudget,
    *,
    offset_mm: float,
    scale: float,
    u_correction_mm: float,
    replaced: tuple[str, ...] = CALIBRATED_COMPONENTS,
) -> DepthBudget:
    """The budget of the calibrated depth ``a + b d``: the calibrated components replaced by the calibration (pure).

    Parameters
    ----------
    budget : DepthBudget
        The hole's budget (:func:`depth_budget`).
    offset_mm, scale : float
        The calibration's depth offset ``a`` (mm) and scale ``b``.
    u_correction_mm : float
        Standard uncertainty of ``a + b d`` from the calibration alone at this depth, mm.
    replaced : tuple of str
        The components the calibration measured (default :data:`CALIBRATED_COMPONENTS`; leave ``standoff`` out
        when the depth used a standoff measured at the hole).

    Returns
    -------
    DepthBudget
        Depth ``a + b d``; components: the kept ones times ``|b|`` and ``calibration``; sensitivities as the
        input's times ``b``.

    Raises
    ------
    KeyError
        A replaced name that is not a component of the budget.
    """
    missing = [k for k in replaced if k not in budget.components_mm]
    if missing:
        raise KeyError(f"calibrated_budget: {missing} are not components of the budget")
    u, big_u = calibrated_uncertainty_mm(
        budget.u_depth_mm,
        {k: budget.components_mm[k] for k in replaced},
        scale=scale,
        u_correction_mm=u_correction_mm,
        coverage_factor=budget.coverage_factor,
    )
    comp = {k: abs(scale) * v for k, v in budget.components_mm.items() if k not in replaced}
    comp["calibration"] = u_correction_mm
    return DepthBudget(
        offset_mm + scale * budget.depth_mm,
        comp,
        {k: scale * v for k, v in budget.sensitivities.items()},
        u,
        big_u,
        budget.coverage_factor,
    )
