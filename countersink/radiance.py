"""The panel's radiance from an intensity frame, and the photoreceptor bandwidth it sets for the sensor-lag term.

Why
---
A DVS pixel's photoreceptor is a first-order low-pass of its log intensity whose bandwidth is proportional to the
photocurrent (Lichtsteiner, Posch and Delbruck, IEEE JSSC 2008; v2e, Hu, Liu and Delbruck 2021): ``f_c(I) = f_fs
min(I, 1)``, ``I`` the intensity relative to the one at which the camera's stated bandwidth ``f_fs`` applies. The
budget's lag term (:func:`countersink.uncertainty.sensor_lag_std_px`) bounds the difference of the lags of a ring's
leading and trailing halves by the lit panel's time constant ``1 / (2 pi f_fs)``; on a dark finish the pixels are
slower and the difference is larger (``docs/uncertainty.md``, "Ablation of the biased dev cells"). The events do not
show the absolute intensity (they are changes of log intensity), an intensity frame does: a DAVIS sensor's APS frame
is read from the same photodiodes as its events, linear in the photocurrent, so with the exposure set so that its full
scale is the photocurrent of ``f_fs`` (:class:`IntensityFrame`), ``DN / full scale`` is the ``I`` of the bandwidth
law. Nothing here reads a label of the part: only the frame, the detected holes and the commanded image flow.

What is read (:func:`read_hole_radiance`)
------------------------------------------
Around each detected countersink (its centre moved by the commanded flow from the result's reference time to the
frame's, then refined on the frame's dark bore), the median relative intensity of the panel (an annulus just outside
``R``), the cone wall (the middle of ``[r, R]``) and the bore (inside ``r``), the panel and the wall in the ring's
leading and trailing sectors (within 45 deg of the flow, ahead of and behind the centre): the halves whose lags
differ.

The bandwidth (:func:`lag_cutoff_hz`)
-------------------------------------
Each edge's lag difference is bounded by the time constant at the darker of its two sides, ``tau = 1 / (2 pi f_fs
I_dark)``: the outer edge (panel against wall) at the darker of the panel and the wall, the inner edge at the wall.
The inner edge's other side, the bore, is not what bounds it: a transition into the bore is tens of time constants
slow (``I`` 0.004-0.16), its events trail into the bore, and the fitted inner ring is the wall's (on the lit cells of
the stress grid, bore at 0.004-0.03, the inner radius is within 0.2 px of the truth where ``tau / I_bore`` would put
it 10-30 px off). With the two rings independent and rectangular as in the lit-panel term, ``u(R - r)^2 = (pi w /
(8 sqrt 3))^2 (tau_i^2 + tau_o^2)``, which is :func:`~countersink.uncertainty.sensor_lag_std_px` at the bandwidth
``f = f_fs / sqrt((1 / I_i^2 + 1 / I_o^2) / 2)``: a lit panel (``I = 1`` on both) gives back ``f_fs``, the
lit-panel term exactly. A bound, not a correction: the first-order step model's predicted lag difference
(``tau / I_to`` of each half) missed the dev cells' measured radius errors by 0.3-0.5 px (``docs/uncertainty.md``,
"The sensor lag from the panel's radiance").
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np

#: half-angle of the leading and trailing sectors about the flow direction, deg: the halves of a ring whose
#: transitions are along the sweep (the radius error of a lag is ``-(delta_L - delta_T) w pi / 8`` from them)
SECTOR_HALF_ANGLE_DEG = 45.0
#: annuli keep this far from an edge, px: the lens blur (0.3 px sigma) and the pixel's box (1 px) and the
#: frame's motion blur (:class:`countersink.simulation.aps.ApsParameters`: 0.25 px per sub-frame) stay inside it
EDGE_MARGIN_PX = 2.0
#: the wall's reading is the middle of the cone, this fraction of ``R - r`` away from either edge
WALL_MARGIN_FRACTION = 0.3


@dataclass(frozen=True)
class IntensityFrame:
    """An intensity (APS) frame of the panel, from the pixels that give the events.

    Attributes
    ----------
    dn : numpy.ndarray of int, shape (rows, cols)
        The frame in digital numbers, rows from ``row0`` of the sensor.
    full_scale_dn : int
        The reading of the photocurrent at which the camera's stated photoreceptor bandwidth applies (the
        exposure is set so; the ADC's top code, e.g. 1023 of a 10-bit ADC): ``dn / full_scale_dn`` is the
        relative intensity ``I`` of the bandwidth law ``f_c = f_fs min(I, 1)``; brighter pixels clip, as the
        bandwidth does.
    t_us : int
        Middle of the exposure, in the events' clock, us.
    read_noise_dn : float
        The stated read noise, DN rms (the reading's uncertainty).
    row0 : int
        Sensor row of ``dn[0]``.
    """

    dn: np.ndarray
    full_scale_dn: int
    t_us: int
    read_noise_dn: float = 0.0
    row0: int = 0

    def __post_init__(self) -> None:
        a = np.asarray(self.dn)
        if a.ndim != 2 or a.size == 0 or not np.issubdtype(a.dtype, np.integer):
            raise ValueError(f"IntensityFrame.dn must be a non-empty 2-D integer array, got {a.dtype} {a.shape}")
        if not (isinstance(self.full_scale_dn, int | np.integer) and self.full_scale_dn > 0):
            raise ValueError(f"IntensityFrame.full_scale_dn must be a positive integer, got {self.full_scale_dn!r}")
        if a.min() < 0 or a.max() > self.full_scale_dn:
            raise ValueError(
                f"IntensityFrame.dn must lie in [0, full_scale_dn = {self.full_scale_dn}], got [{a.min()}, {a.max()}]"
            )
        if not (math.isfinite(self.read_noise_dn) and self.read_noise_dn >= 0):
            raise ValueError(f"IntensityFrame.read_noise_dn must be finite and >= 0, got {self.read_noise_dn!r}")
        if not (isinstance(self.row0, int | np.integer) and self.row0 >= 0):
            raise ValueError(f"IntensityFrame.row0 must be an integer >= 0, got {self.row0!r}")

    def relative_intensity(self) -> np.ndarray:
        """``dn / full_scale_dn``: the photocurrent relative to the full-bandwidth one (dimensionless)."""
        return np.asarray(self.dn, dtype=np.float64) / float(self.full_scale_dn)


@dataclass(frozen=True)
class HoleRadiance:
    """The relative intensities around one countersink in a frame (each the median of its pixels).

    Attributes
    ----------
    center_px : (float, float)
        The hole's centre in the frame (sensor coordinates), refined on the dark bore, px.
    panel, wall, bore : float
        Whole annulus / cone middle / bore disc.
    panel_leading, panel_trailing, wall_leading, wall_trailing : float
        The panel and the wall within :data:`SECTOR_HALF_ANGLE_DEG` of the flow, ahead of and behind the centre.
    """

    center_px: tuple[float, float]
    panel: float
    wall: float
    bore: float
    panel_leading: float
    panel_trailing: float
    wall_leading: float
    wall_trailing: float

    @property
    def inner_dark(self) -> float:
        """The intensity that bounds the inner edge's lag difference: the wall's darker half."""
        return min(self.wall_leading, self.wall_trailing)

    @property
    def outer_dark(self) -> float:
        """The intensity that bounds the outer edge's: the darkest of the panel's and the wall's halves."""
        return min(self.panel_leading, self.panel_trailing, self.wall_leading, self.wall_trailing)


def _median(values: np.ndarray) -> float:
    return float(np.median(values)) if values.size else float("nan")


def read_hole_radiance(
    intensity: np.ndarray,
    center_px: tuple[float, float],
    r_px: float,
    R_px: float,
    flow_px_s: tuple[float, float],
    *,
    row0: int = 0,
    search_px: float = 4.0,
) -> HoleRadiance | None:
    """The panel, wall and bore intensities around one countersink of a frame (pure).

    Parameters
    ----------
    intensity : numpy.ndarray, shape (rows, cols)
        Relative intensity (:meth:`IntensityFrame.relative_intensity`).
    center_px : (float, float)
        Predicted centre of the hole in the frame (sensor coordinates), px.
    r_px, R_px : float
        The hole's fitted inner and outer radius, px (``0 < r < R``).
    flow_px_s : (float, float)
        Image flow (px/s): its direction names the leading and trailing sectors.
    row0 : int
        Sensor row of ``intensity[0]``.
    search_px : float
        How far the hole may lie from the prediction, px (the events' readout latency times the image speed, the
        fit's centre error): the centre is refined within it, as the centroid of the bore's dark pixels.

    Returns
    -------
    HoleRadiance or None
        None when the ring with its panel annulus is not wholly inside the frame, or a sector is empty.

    Raises
    ------
    ValueError
        Radii not ``0 < r < R`` and finite, a flow of zero length or not finite, or a negative ``search_px``.
    """
    if not (math.isfinite(r_px) and math.isfinite(R_px) and 0 < r_px < R_px):
        raise ValueError(f"read_hole_radiance: radii must satisfy 0 < r < R, got r={r_px!r}, R={R_px!r}")
    fx, fy = float(flow_px_s[0]), float(flow_px_s[1])
    speed = math.hypot(fx, fy)
    if not (math.isfinite(speed) and speed > 0):
        raise ValueError(f"read_hole_radiance: flow_px_s must be finite and non-zero, got {flow_px_s!r}")
    if not (math.isfinite(search_px) and search_px >= 0):
        raise ValueError(f"read_hole_radiance: search_px must be finite and >= 0, got {search_px!r}")
    img = np.asarray(intensity, dtype=np.float64)
    rows, cols = img.shape
    w = R_px - r_px
    outer = R_px + EDGE_MARGIN_PX + max(w, 3.0)  # the panel annulus' outer radius
    cx, cy = float(center_px[0]), float(center_px[1]) - row0
    reach = outer + search_px + 1.0
    if cx - reach < 0 or cy - reach < 0 or cx + reach > cols - 1 or cy + reach > rows - 1:
        return None
    x0, x1 = int(math.floor(cx - reach)), int(math.ceil(cx + reach)) + 1
    y0, y1 = int(math.floor(cy - reach)), int(math.ceil(cy + reach)) + 1
    sub = img[y0:y1, x0:x1]
    yy, xx = np.mgrid[y0:y1, x0:x1].astype(np.float64)

    def rings(c: tuple[float, float]) -> tuple[np.ndarray, ...]:
        dx, dy = xx - c[0], yy - c[1]
        rho = np.hypot(dx, dy)
        along = (dx * fx + dy * fy) / (np.maximum(rho, 1e-9) * speed)
        cos_s = math.cos(math.radians(SECTOR_HALF_ANGLE_DEG))
        panel = (rho > R_px + EDGE_MARGIN_PX) & (rho <= outer)
        wall = (rho > r_px + WALL_MARGIN_FRACTION * w) & (rho < R_px - WALL_MARGIN_FRACTION * w)
        return rho, panel, wall, along >= cos_s, along <= -cos_s

    c = (cx, cy)
    for _ in range(2):  # refine the centre on the bore: the darkest disc of the ring
        rho, panel, wall, _, _ = rings(c)
        bore_level = _median(sub[rho < 0.5 * r_px])
        lit = min(_median(sub[panel]), _median(sub[wall]))
        if not (math.isfinite(bore_level) and math.isfinite(lit) and lit > bore_level):
            break
        dark = (sub < 0.5 * (bore_level + lit)) & (rho < r_px + search_px)
        if not dark.any():
            break
        new = (float(xx[dark].mean()), float(yy[dark].mean()))
        if math.hypot(new[0] - cx, new[1] - cy) > search_px:
            break
        c = new
    rho, panel, wall, lead, trail = rings(c)
    bore = rho < r_px - EDGE_MARGIN_PX
    parts = [panel & lead, panel & trail, wall & lead, wall & trail]
    if not all(p.any() for p in parts) or not bore.any():
        return None
    return HoleRadiance(
        (c[0], c[1] + row0),
        _median(sub[panel]),
        _median(sub[wall]),
        _median(sub[bore]),
        *(_median(sub[p]) for p in parts),
    )


def lag_cutoff_hz(reading: HoleRadiance, full_scale_cutoff_hz: float, floor: float) -> float:
    """The photoreceptor bandwidth for the sensor-lag term at a hole's measured radiance, Hz (pure).

    ``f = f_fs / sqrt((1 / I_i^2 + 1 / I_o^2) / 2)`` with ``I_i`` = :attr:`HoleRadiance.inner_dark`, ``I_o`` =
    :attr:`HoleRadiance.outer_dark`, each clipped to ``[floor, 1]`` (module docstring): the bandwidth at which
    :func:`countersink.uncertainty.sensor_lag_std_px` gives the two rings' lag bounds in quadrature.

    Parameters
    ----------
    reading : HoleRadiance
    full_scale_cutoff_hz : float
        The camera's stated photoreceptor bandwidth at full intensity, Hz (> 0).
    floor : float
        The smallest intensity the frame resolves (one DN over the full scale): a side that reads darker is
        taken at it, so a black reading gives a very slow pixel, never an infinitely fast one.

    Returns
    -------
    float
        Hz, in ``(0, full_scale_cutoff_hz]``.

    Raises
    ------
    ValueError
        A bandwidth not positive and finite, a floor outside (0, 1], or a reading that is not finite.
    """
    if not (math.isfinite(full_scale_cutoff_hz) and full_scale_cutoff_hz > 0):
        raise ValueError(f"lag_cutoff_hz: full_scale_cutoff_hz must be finite and > 0, got {full_scale_cutoff_hz!r}")
    if not (math.isfinite(floor) and 0 < floor <= 1):
        raise ValueError(f"lag_cutoff_hz: floor must lie in (0, 1], got {floor!r}")
    i_in, i_out = reading.inner_dark, reading.outer_dark
    if not (math.isfinite(i_in) and math.isfinite(i_out)):
        raise ValueError(f"lag_cutoff_hz: the reading is not finite (inner {i_in!r}, outer {i_out!r})")
    i_in, i_out = (min(max(v, floor), 1.0) for v in (i_in, i_out))
    return full_scale_cutoff_hz / math.sqrt(0.5 * (1.0 / i_in**2 + 1.0 / i_out**2))


class SeenHole(Protocol):
    """A detected countersink as the frame reading needs it (a :class:`countersink.measure.HoleResult` is one): its
    fitted centre (px) at its reference time ``t_ref_us`` (the events' clock, us) and its radii (px)."""

    @property
    def center_px(self) -> tuple[float, float]: ...
    @property
    def t_ref_us(self) -> int | float: ...
    @property
    def r_px(self) -> float: ...
    @property
    def R_px(self) -> float: ...


def frame_lag_cutoffs(
    frame: IntensityFrame,
    holes: Sequence[SeenHole],
    flow_px_s: tuple[float, float],
    full_scale_cutoff_hz: float,
    *,
    search_px: float = 4.0,
) -> tuple[list[float | None], list[HoleRadiance | None]]:
    """Each detected countersink's lag-term bandwidth from one frame of the sweep (pure).

    A hole in the frame (its centre moved by ``flow_px_s`` from ``t_ref_us`` to the frame's time) gets the bandwidth
    of its own reading (:func:`lag_cutoff_hz`); one outside it gets the lowest bandwidth read in the frame (the same
    panel, finish and light; the slowest of its holes, so the bound is not loosened); with no hole read, None (the
    caller keeps the lit-panel default and should say so).

    Parameters
    ----------
    frame : IntensityFrame
    holes : sequence of SeenHole
        The sweep's measured countersinks (e.g. their results).
    flow_px_s : (float, float)
        The commanded image flow, px/s.
    full_scale_cutoff_hz : float
        The camera's stated bandwidth at full intensity, Hz.
    search_px : float
        As :func:`read_hole_radiance`.

    Returns
    -------
    cutoffs : list of float or None
        Per hole, Hz.
    readings : list of HoleRadiance or None
        Per hole, its own reading (None: not in the frame).
    """
    img = frame.relative_intensity()
    floor = 1.0 / frame.full_scale_dn
    readings: list[HoleRadiance | None] = []
    for h in holes:
        dt_s = (float(frame.t_us) - float(h.t_ref_us)) * 1e-6
        c = (h.center_px[0] + flow_px_s[0] * dt_s, h.center_px[1] + flow_px_s[1] * dt_s)
        ok = all(math.isfinite(v) for v in (*c, h.r_px, h.R_px)) and 0 < h.r_px < h.R_px
        readings.append(
            read_hole_radiance(img, c, h.r_px, h.R_px, flow_px_s, row0=frame.row0, search_px=search_px) if ok else None
        )
    own = [None if r is None else lag_cutoff_hz(r, full_scale_cutoff_hz, floor) for r in readings]
    read = [f for f in own if f is not None]
    fallback = min(read) if read else None
    return [f if f is not None else fallback for f in own], readings
