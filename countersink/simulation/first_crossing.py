"""Where a simulated DVS pixel fires its first event of a passing edge: the distance of the edge's centre from it.

A model of one pixel of :mod:`countersink.simulation.dvs` crossed by one straight edge of the renderer
(:mod:`countersink.simulation.scene`), for studies of where an edge's events sit (``benchmarks/edge_profile_tilt.py``,
docs/standoff.md "Third round"). The pixel samples the optics' blend of the two sides in linear radiance,
``I(s) = I_from + (I_to - I_from) Phi(s / sigma)`` (``s`` the edge centre's position past the pixel along its
normal; ``sigma`` the renderer's footprint, ``sqrt(1/12 + psf^2)``), takes ``L = ln(I + dark)``, low-passes it with
the bandwidth ``2 pi f_c min(I, 1)`` (the simulator's photoreceptor: dark pixels are slower) and fires when the
filtered ``L`` has moved ``need`` from its level before the edge. ``need`` is the pixel's threshold, less the part
of it its reference had already used up: a pixel whose level sits ``r`` above its reference (the texture's drift
since it was last released) needs ``theta - r`` to fire ON and ``theta + r`` to fire OFF.

Within one refractory period (0.5 ms) of the first event the pixel fires nothing and its reference follows the
input, so on a fast edge the first crossing is the only event: its position is the edge's, moved by the distance
this module computes.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.special import ndtr

from countersink.simulation.dvs import DvsParameters

#: How far past the pixel the edge's centre is followed before the pixel counts as never firing, px: beyond it the
#: low-pass's lag would be more than the width of a countersink's annulus at the simulator's speeds.
MAX_PAST_PX = 8.0


def first_crossing_px(
    i_from,
    i_to,
    need,
    sigma_px: float,
    speed_px_s,
    dvs: DvsParameters,
    step_px: float = 0.005,
) -> np.ndarray:
    """Distance of a step edge's centre before the pixel when the pixel fires its first event of it, px.

    Parameters
    ----------
    i_from, i_to : array_like
        Radiance before and after the edge, the simulator's units (a lit surface about 1), > 0.
    need : array_like
        Change of the filtered log intensity that fires the pixel, log units, > 0 (its threshold, plus or minus
        where its reference sat; see the module).
    sigma_px : float
        Spread of the step's profile (the CDF's standard deviation), px, > 0.
    speed_px_s : array_like
        The edge's speed along its normal across the pixel, px/s, > 0 (the image flow times the cosine between
        the flow and the edge's normal).
    dvs : DvsParameters
        The pixel's low-pass (``cutoff_hz``; 0: none) and ``dark_level``.
    step_px : float
        Integration step along the edge's path, px (the low-pass is integrated exactly over each step).

    Returns
    -------
    numpy.ndarray
        The broadcast shape of the inputs. Positive: the pixel fires before the edge's centre reaches it, so its
        event sits that far ahead of the edge along the edge's motion; negative: after (the low-pass's lag). NaN
        where it does not fire within :data:`MAX_PAST_PX` past the centre (``need`` beyond the step).

    Raises
    ------
    ValueError
        A radiance, ``need``, ``sigma_px``, speed or ``step_px`` that is not finite and positive.
    """
    arrs = np.broadcast_arrays(*(np.asarray(a, dtype=np.float64) for a in (i_from, i_to, need, speed_px_s)))
    for name, a in zip(("i_from", "i_to", "need", "speed_px_s"), arrs, strict=True):
        if not (np.all(np.isfinite(a)) and np.all(a > 0)):
            raise ValueError(f"first_crossing_px: {name} must be finite and > 0, got {a[~(np.isfinite(a) & (a > 0))]}")
    for name, v in (("sigma_px", sigma_px), ("step_px", step_px)):
        if not (math.isfinite(v) and v > 0):
            raise ValueError(f"first_crossing_px: {name} must be finite and > 0 (px), got {v!r}")
    i0, i1, need_a, speed = arrs
    l0 = np.log(i0 + dvs.dark_level)
    lp = l0.copy()
    out = np.full(l0.shape, np.nan)
    dt = step_px / speed
    for s in np.arange(-6.0 * sigma_px - 1.0, MAX_PAST_PX, step_px):
        inten = i0 + (i1 - i0) * ndtr(s / sigma_px)
        l_new = np.log(inten + dvs.dark_level)
        if dvs.cutoff_hz > 0:
            lp += -np.expm1(-2.0 * math.pi * dvs.cutoff_hz * np.minimum(inten, 1.0) * dt) * (l_new - lp)
        else:
            lp = l_new
        fired = np.isnan(out) & (np.abs(lp - l0) >= need_a)
        out[fired] = -s
        if not np.isnan(out).any():
            break
    return out
