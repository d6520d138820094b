"""An intensity (APS) frame of a simulated sweep, as a DAVIS sensor reads it beside its events.

A DAVIS pixel reads its photodiode two ways: the DVS circuit (the events, :mod:`countersink.simulation.dvs`) and an
active-pixel (APS) readout, a global-shutter frame linear in the photocurrent. The frame is the scene's radiance
(:func:`countersink.simulation.scene.render_frame`, the same renderer, scene and poses as the events) averaged over
the exposure (motion blur: sub-frames at most :data:`MAX_SUBFRAME_MOTION_PX` apart), over the intensity at which
the exposure's full scale is set, with photon shot noise, read noise and the ADC's quantisation
(:class:`ApsParameters`), clipped to the full scale. The simulator's radiance is normalised so that the
photoreceptor's stated bandwidth applies at intensity 1 (``min(I, 1)`` in :mod:`countersink.simulation.dvs`), so
a full scale of 1 makes ``DN / full scale`` the relative intensity of the bandwidth law: the calibration a real rig
makes once, setting the exposure so that its lit reference reads full scale.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from countersink.radiance import IntensityFrame
from countersink.simulation.scene import render_image
from countersink.simulation.sweep import SweepResult

#: the frame's sub-frames are at most this far apart on the image, px (the motion blur's sampling)
MAX_SUBFRAME_MOTION_PX = 0.25


@dataclass(frozen=True)
class ApsParameters:
    """The APS readout (assumptions of the order of a DAVIS346's, stated, not a datasheet's).

    Attributes
    ----------
    bits : int
        ADC resolution: 10 bits (full scale 1023 DN).
    full_scale_intensity : float
        Radiance (the simulator's units, lit surface ~1) that reads full scale: 1, the intensity of the
        photoreceptor's stated bandwidth.
    read_noise_rel : float
        Read noise, rms, over the full scale: 10^(-55/20) = 0.0018 (a 55 dB readout).
    full_well_e : float
        Electrons at full scale (photon shot noise ``sqrt(N)``): 10,000 (0 turns the shot noise off).
    exposure_s : float
        Exposure, s: 100 us (1 px of motion blur at 10^4 px/s, the fastest stress cells').
    """

    bits: int = 10
    full_scale_intensity: float = 1.0
    read_noise_rel: float = 10.0 ** (-55.0 / 20.0)
    full_well_e: float = 10_000.0
    exposure_s: float = 100e-6

    def __post_init__(self) -> None:
        if not (isinstance(self.bits, int) and 1 <= self.bits <= 16):
            raise ValueError(f"ApsParameters.bits must be an integer in [1, 16], got {self.bits!r}")
        for name in ("full_scale_intensity", "read_noise_rel", "full_well_e", "exposure_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"ApsParameters.{name} must be finite and >= 0, got {v!r}")
        if self.full_scale_intensity == 0:
            raise ValueError("ApsParameters.full_scale_intensity must be > 0")

    @property
    def full_scale_dn(self) -> int:
        return 2**self.bits - 1


def aps_frame(
    sim: SweepResult, t_us: float, rng: np.random.Generator, params: ApsParameters | None = None
) -> IntensityFrame:
    """The full-sensor intensity frame of a sweep whose exposure is centred at trajectory time ``t_us``.

    Parameters
    ----------
    sim : SweepResult
        A sweep simulated by :func:`countersink.simulation.sweep.simulate_sweep` (which keeps its scene).
    t_us : float
        Middle of the exposure, in the trajectory's time base (us from the sweep's start).
    rng : numpy.random.Generator
        The frame's noise.
    params : ApsParameters, optional

    Returns
    -------
    IntensityFrame
        Stamped in the events' clock (``t_us`` plus the recording's epoch offset; the events' readout latency is
        theirs, not the frame's).

    Raises
    ------
    ValueError
        A sweep without its scene, or ``t_us`` outside the trajectory.
    """
    p = params or ApsParameters()
    if sim.scene is None:
        raise ValueError("aps_frame: the SweepResult holds no scene (simulate it with simulate_sweep)")
    traj = sim.trajectory
    if not traj.t_us[0] <= t_us <= traj.t_us[-1]:
        raise ValueError(f"aps_frame: t_us {t_us!r} is outside the trajectory [{traj.t_us[0]}, {traj.t_us[-1]}] us")
    cam = sim.metadata.camera
    vv, uu = np.mgrid[0 : cam.height_px, 0 : cam.width_px]
    rays = np.ascontiguousarray(cam.pixel_rays(uu, vv).reshape(cam.height_px, cam.width_px, 3))
    # sub-frames over the exposure, close enough that the motion between two is below MAX_SUBFRAME_MOTION_PX
    half = 0.5 * p.exposure_s * 1e6
    ends, _ = traj.poses_at(np.array([t_us - half, t_us + half]))
    motion_px = float(np.linalg.norm(ends[1] - ends[0])) * cam.focal_px / float(ends[:, 2].min())
    n = max(1, math.ceil(motion_px / MAX_SUBFRAME_MOTION_PX))
    times = t_us + (np.arange(n) + 0.5 - 0.5 * n) * (2.0 * half / n)
    pos, rmats = traj.poses_at(times)
    img = np.zeros((cam.height_px, cam.width_px))
    for k in range(n):
        img += render_image(sim.scene, pos[k], rmats[k], rays, cam.focal_px)
    rel = np.clip(img / n / p.full_scale_intensity, 0.0, None)
    if p.full_well_e > 0:
        rel = rng.poisson(rel * p.full_well_e) / p.full_well_e
    rel = rel + rng.normal(0.0, p.read_noise_rel, rel.shape)
    fs = p.full_scale_dn
    dn = np.clip(np.rint(rel * fs), 0, fs).astype(np.int32)
    epoch = int(sim.metadata.extra.get("epoch_us", 0))
    return IntensityFrame(dn, fs, int(round(t_us)) + epoch, read_noise_dn=p.read_noise_rel * fs, row0=0)
