"""Physically based sweep simulator: workpiece geometry, optics, appearance and a per-pixel DVS model."""

from countersink.simulation.dvs import PRESETS, DvsParameters, preset
from countersink.simulation.scene import Appearance
from countersink.simulation.sweep import SweepConfig, SweepResult, simulate_sweep
from countersink.simulation.trajectory import Trajectory, linear_sweep

__all__ = [
    "PRESETS",
    "Appearance",
    "DvsParameters",
    "SweepConfig",
    "SweepResult",
    "Trajectory",
    "linear_sweep",
    "preset",
    "simulate_sweep",
]
