"""Camera trajectories: a time series of camera poses in the panel frame.

Frames: the panel frame has X along the hole line, Y across it, Z out of the surface (surface at Z = 0).
The camera frame is OpenCV's: x right, y down, z along the optical axis. Looking straight down with x
along the panel's X, the camera-to-panel rotation has columns (X, -Y, -Z).

Any pose series can drive the simulator (the robot kinematics issue produces one from joint states);
:func:`linear_sweep` makes the paper's constant-velocity sweep with optional speed ripple and lateral drift
(a robot's tracking error).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

LOOK_DOWN = Rotation.from_matrix(np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]]))


@dataclass(frozen=True)
class Trajectory:
    """Camera poses over time.

    Attributes
    ----------
    t_us : numpy.ndarray of int64, shape (N,)
        Strictly increasing sample times, microseconds.
    position_mm : numpy.ndarray, shape (N, 3)
        Camera optical centre in the panel frame, mm.
    rotation : scipy.spatial.transform.Rotation, N rotations
        Camera-to-panel rotations.
    """

    t_us: np.ndarray
    position_mm: np.ndarray
    rotation: Rotation

    def __post_init__(self) -> None:
        t = np.asarray(self.t_us)
        if t.ndim != 1 or len(t) < 2:
            raise ValueError("a trajectory needs at least two poses")
        if np.any(np.diff(t) <= 0):
            i = int(np.flatnonzero(np.diff(t) <= 0)[0]) + 1
            raise ValueError(f"trajectory times must increase strictly (sample {i}: {t[i - 1]} -> {t[i]} us)")
        if self.position_mm.shape != (len(t), 3) or len(self.rotation) != len(t):
            raise ValueError("trajectory positions/rotations must have one row per time sample")
        if not np.all(np.isfinite(self.position_mm)):
            raise ValueError("trajectory positions must be finite")

    @property
    def duration_us(self) -> int:
        return int(self.t_us[-1] - self.t_us[0])

    def poses_at(self, t_us: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Interpolated poses: positions (M, 3) mm (linear) and camera-to-panel matrices (M, 3, 3) (slerp)."""
        t = np.clip(np.asarray(t_us, dtype=float), self.t_us[0], self.t_us[-1])
        pos = np.column_stack([np.interp(t, self.t_us, self.position_mm[:, i]) for i in range(3)])
        rot = Slerp(self.t_us.astype(float), self.rotation)(t)
        return pos, rot.as_matrix()

    def velocity_camera_m_s(self, t_us: np.ndarray) -> np.ndarray:
        """Linear velocity of the camera in its own frame (m/s), finite differences of the poses."""
        t = np.asarray(t_us, dtype=float)
        h = 50.0
        p1, rmat = self.poses_at(t - h)
        p2, _ = self.poses_at(t + h)
        v_panel_mm_us = (p2 - p1) / (2 * h)
        return np.einsum("nji,nj->ni", rmat, v_panel_mm_us) * 1e3  # mm/us -> m/s


def linear_sweep(
    start_mm: tuple[float, float],
    length_mm: float,
    speed_m_s: float,
    *,
    standoff_mm: float = 90.0,
    speed_ripple: float = 0.0,
    ripple_hz: float = 2.0,
    lateral_drift_mm: float = 0.0,
    drift_hz: float = 0.5,
    rate_hz: float = 1000.0,
    t0_us: int = 0,
    rng: np.random.Generator | None = None,
) -> Trajectory:
    """Constant-velocity sweep along +X at ``standoff_mm`` above the panel, camera looking straight down.

    Parameters
    ----------
    start_mm : (x, y)
        Where the optical axis meets the panel at the start.
    length_mm : float
        Sweep length along X.
    speed_m_s : float
        Nominal speed (0.05 to 2 m/s in the evaluation).
    speed_ripple : float
        Relative amplitude of a sinusoidal speed ripple (0.02 = +-2 %), frequency ``ripple_hz``.
    lateral_drift_mm : float
        Amplitude of a slow sinusoidal drift across the line (Y) and in standoff (Z, half amplitude),
        frequency ``drift_hz``; a robot's tracking error.
    rate_hz : float
        Pose sample rate (a robot controller's rate is 250 Hz to 1 kHz).
    rng : numpy.random.Generator, optional
        Draws the ripple/drift phases (deterministic phases when None).
    """
    if not 0 < speed_m_s <= 10:
        raise ValueError(f"speed_m_s must be in (0, 10], got {speed_m_s}")
    if not standoff_mm > 0:
        raise ValueError(f"standoff_mm must be positive, got {standoff_mm}")
    speed_mm_s = speed_m_s * 1e3
    duration_s = length_mm / speed_mm_s
    n = max(int(np.ceil(duration_s * rate_hz)) + 1, 2)
    t_s = np.linspace(0.0, duration_s, n)
    ph = rng.uniform(0, 2 * np.pi, 3) if rng is not None else np.zeros(3)
    # Ripple integrates to a position term; its mean is zero so the sweep still covers length_mm.
    x = start_mm[0] + speed_mm_s * t_s
    if speed_ripple:
        w = 2 * np.pi * ripple_hz
        x = x + speed_ripple * speed_mm_s / w * (np.sin(w * t_s + ph[0]) - np.sin(ph[0]))
    y = np.full(n, float(start_mm[1]))
    z = np.full(n, float(standoff_mm))
    if lateral_drift_mm:
        wd = 2 * np.pi * drift_hz
        y = y + lateral_drift_mm * (np.sin(wd * t_s + ph[1]) - np.sin(ph[1]))
        z = z + 0.5 * lateral_drift_mm * (np.sin(wd * t_s + ph[2]) - np.sin(ph[2]))
    t_us = t0_us + np.round(t_s * 1e6).astype(np.int64)
    return Trajectory(t_us, np.column_stack([x, y, z]), Rotation.concatenate([LOOK_DOWN] * n))
