"""Metadata a recording carries beside its events: sensor, intrinsics and, where known, the sweep."""

from __future__ import annotations

import json
from dataclasses import dataclass, field

from countersink.camera import CameraIntrinsics, ConfigError


@dataclass(frozen=True)
class SweepInfo:
    """The commanded sweep, where known.

    Attributes
    ----------
    velocity_camera_m_s : tuple of 3 float
        Camera linear velocity in its own frame (x right, y down, z along the optical axis), m/s.
    standoff_mm : float
        Distance from the optical centre to the panel surface along the optical axis, mm.
    angular_velocity_camera_rad_s : tuple of 3 float
        Camera angular velocity in its own frame, rad/s (zero for the paper's linear sweeps).
    """

    velocity_camera_m_s: tuple[float, float, float]
    standoff_mm: float
    angular_velocity_camera_rad_s: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def to_dict(self) -> dict:
        return {
            "velocity_camera_m_s": list(self.velocity_camera_m_s),
            "standoff_mm": self.standoff_mm,
            "angular_velocity_camera_rad_s": list(self.angular_velocity_camera_rad_s),
        }

    @classmethod
    def from_dict(cls, d: dict, where: str = "sweep") -> SweepInfo:
        try:
            v = tuple(float(c) for c in d["velocity_camera_m_s"])
            w = tuple(float(c) for c in d.get("angular_velocity_camera_rad_s", (0.0, 0.0, 0.0)))
            standoff = float(d["standoff_mm"])
        except KeyError as exc:
            raise ConfigError(f"{where}: missing key {exc.args[0]!r}") from None
        except (TypeError, ValueError) as exc:
            raise ConfigError(f"{where}: {exc}") from None
        if len(v) != 3 or len(w) != 3:
            raise ConfigError(f"{where}: velocities must have 3 components")
        if not standoff > 0:
            raise ConfigError(f"{where}: standoff_mm must be positive, got {standoff}")
        return cls(velocity_camera_m_s=v, standoff_mm=standoff, angular_velocity_camera_rad_s=w)  # type: ignore[arg-type]


@dataclass(frozen=True)
class RecordingMetadata:
    """What a recording says about itself.

    Attributes
    ----------
    width_px, height_px : int
        Sensor resolution (always known).
    camera : CameraIntrinsics or None
        Intrinsics, where known.
    sweep : SweepInfo or None
        The sweep, where known.
    sensor : str
        Sensor model or serial, free text.
    extra : dict
        Anything else (JSON-serialisable), kept as it is.
    """

    width_px: int
    height_px: int
    camera: CameraIntrinsics | None = None
    sweep: SweepInfo | None = None
    sensor: str = ""
    extra: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        return {
            "width_px": self.width_px,
            "height_px": self.height_px,
            "camera": self.camera.to_dict() if self.camera else None,
            "sweep": self.sweep.to_dict() if self.sweep else None,
            "sensor": self.sensor,
            "extra": self.extra,
        }

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), sort_keys=True)

    @classmethod
    def from_dict(cls, d: dict, where: str = "metadata") -> RecordingMetadata:
        try:
            return cls(
                width_px=int(d["width_px"]),
                height_px=int(d["height_px"]),
                camera=CameraIntrinsics.from_dict(d["camera"], where) if d.get("camera") else None,
                sweep=SweepInfo.from_dict(d["sweep"], where) if d.get("sweep") else None,
                sensor=str(d.get("sensor", "")),
                extra=dict(d.get("extra") or {}),
            )
        except KeyError as exc:
            raise ConfigError(f"{where}: missing key {exc.args[0]!r}") from None

    @classmethod
    def from_json(cls, text: str, where: str = "metadata") -> RecordingMetadata:
        try:
            return cls.from_dict(json.loads(text), where)
        except json.JSONDecodeError as exc:
            raise ConfigError(f"{where}: metadata is not valid JSON: {exc}") from None
