"""AEDAT4 (iniVation DV) through iniVation's own dv-processing library.

Reading uses ``dv.io.MonoCameraRecording`` on the stream named ``events``; other streams (frames, IMU,
triggers) are ignored. The sensor size is the event stream's resolution; the sensor name is the
recording's camera name.

Writing uses ``dv.io.MonoCameraWriter`` with ``EventOnlyConfig`` (LZ4 compression by default). Our full
metadata JSON travels *inside* the file, as the custom event-stream attribute ``countersink-metadata``
(dv-processing's ``Config.addStreamMetadata``), which DV and dv-processing carry along and ignore. No
sidecar is written.

dv-processing keeps events time-ordered, so the writer refuses batches whose timestamps go backwards.
Its Python binding has no numpy-to-EventStore conversion, so events are pushed one by one (about 3 M
events/s); reading is vectorised.
"""

from __future__ import annotations

import re
from collections.abc import Iterator

import numpy as np

from countersink.io.base import (
    DEFAULT_CHUNK_SIZE,
    METADATA_KEY,
    EventReader,
    EventWriter,
    PathLike,
    RecordingError,
    assemble,
    metadata_from_json,
)
from countersink.metadata import RecordingMetadata

_STREAM = "events"
# Events per AEDAT4 packet when writing; DV itself writes packets of a few thousand events and its viewer
# handles those best, while much smaller packets waste header space.
_PACKET_EVENTS = 65536
_MAX_COORD = np.iinfo(np.int16).max  # dv stores x, y as int16


def _dv():
    try:
        import dv_processing as dv
    except ImportError as exc:  # pragma: no cover - dv-processing is a declared dependency
        raise RecordingError(f"AEDAT4 needs the dv-processing package ({exc})") from None
    return dv


def dv_message(exc: BaseException) -> str:
    """dv-processing's error text without its C++ source location and stack trace."""
    text = str(exc).split("Stacktrace:")[0].strip()
    lines = [ln.strip() for ln in text.splitlines() if ln.strip()]
    # The first line is often "/project/include/...hpp(313): void dv::io::...()"; skip such lines.
    lines = [ln for ln in lines if not re.match(r"^/\S+\(\d+\):", ln)] or lines
    return " ".join(lines)[:300] or type(exc).__name__


class Aedat4Reader(EventReader):
    """Read the ``events`` stream of an AEDAT4 file in batches.

    Parameters
    ----------
    path : str or os.PathLike
        ``.aedat4`` file.
    chunk_size : int
        Largest batch, in events (dv's packets are regrouped to this size).
    width, height : int, optional
        Ignored unless the file's event stream has no resolution.
    """

    format_name = "aedat4"
    sorted_guaranteed = True

    def __init__(
        self,
        path: PathLike,
        *,
        chunk_size: int = DEFAULT_CHUNK_SIZE,
        width: int | None = None,
        height: int | None = None,
    ) -> None:
        super().__init__(path, chunk_size=chunk_size, width=width, height=height)
        dv = _dv()
        where = str(self.path)
        with open(self.path, "rb") as fh:
            magic = fh.read(12)
        if not magic.startswith(b"#!AER-DAT4"):
            version = magic.split(b"\r")[0].split(b"\n")[0]
            detail = (
                f"starts with {version[:12]!r}" if magic.startswith(b"#!AER-DAT") else "no '#!AER-DAT4' line"
            )
            raise RecordingError(f"{where}: not an AEDAT4 file ({detail})")
        try:
            self._rec = dv.io.MonoCameraRecording(str(self.path))
            has_events = self._rec.isEventStreamAvailable(_STREAM)
            resolution = self._rec.getEventResolution(_STREAM) if has_events else None
            camera = self._rec.getCameraName()
            stream_md = dict(self._rec.getStreamMetadata(_STREAM)) if has_events else {}
            time_range = self._rec.getTimeRange() if has_events else None
        except RuntimeError as exc:
            raise RecordingError(f"{where}: truncated or corrupt AEDAT4 file ({dv_message(exc)})") from None
        if not has_events:
            raise RecordingError(f"{where}: AEDAT4 file has no '{_STREAM}' event stream")
        if time_range is not None:
            self.time_range_us = (int(time_range[0]), int(time_range[1]))
        if METADATA_KEY in stream_md:
            md = metadata_from_json(stream_md[METADATA_KEY], where=f"{where} stream attribute {METADATA_KEY}")
            if resolution is not None and tuple(resolution) != (md.width_px, md.height_px):
                raise RecordingError(
                    f"{where}: stored metadata says {md.width_px}x{md.height_px} but the event stream "
                    f"resolution is {resolution[0]}x{resolution[1]}"
                )
        elif resolution is not None:
            md = RecordingMetadata(width_px=int(resolution[0]), height_px=int(resolution[1]), sensor=camera)
        elif width is not None and height is not None:
            md = RecordingMetadata(width_px=int(width), height_px=int(height), sensor=camera)
        else:
            raise RecordingError(f"{where}: event stream has no resolution; pass width= and height=")
        self.metadata = md

    def _batches(self) -> Iterator[np.ndarray]:
        where = str(self.path)
        rec = self._rec
        offset = 0
        try:
            rec.resetSequentialRead()
            while True:
                store = rec.getNextEventBatch(_STREAM)
                if store is None:
                    return
                arr = store.numpy()
                if arr.size == 0:
                    continue
                batch = assemble(
                    arr["timestamp"], arr["x"], arr["y"], arr["polarity"], where=where, offset=offset
                )
                offset += batch.size
                yield batch
        except RuntimeError as exc:
            raise RecordingError(
                f"{where}: corrupt AEDAT4 data after event {offset} ({dv_message(exc)})"
            ) from None

    def close(self) -> None:
        # dv-processing closes the file when the recording object is destroyed.
        self._rec = None


class Aedat4Writer(EventWriter):
    """Write an event-only AEDAT4 file with dv-processing; our metadata goes into the stream attributes.

    Parameters
    ----------
    path : str or os.PathLike
        Output ``.aedat4``.
    metadata : RecordingMetadata
        Resolution and camera name go into dv's own fields, the rest into ``countersink-metadata``.
    compression : {"lz4", "lz4_high", "zstd", "zstd_high", "none"}
        Packet compression.
    """

    format_name = "aedat4"
    requires_sorted = True

    def __init__(self, path: PathLike, metadata: RecordingMetadata, *, compression: str = "lz4") -> None:
        super().__init__(path, metadata)
        dv = _dv()
        if metadata.width_px > _MAX_COORD or metadata.height_px > _MAX_COORD:
            raise RecordingError(f"{self.path}: AEDAT4 stores int16 coordinates; sensor is too large")
        try:
            kind = getattr(dv.CompressionType, compression.upper())
        except AttributeError:
            raise RecordingError(
                f"{self.path}: unknown AEDAT4 compression {compression!r} "
                f"(choose from {', '.join(k.lower() for k in dv.CompressionType.__members__)})"
            ) from None
        name = metadata.sensor or "countersink"
        try:
            config = dv.io.MonoCameraWriter.EventOnlyConfig(
                name, (metadata.width_px, metadata.height_px), kind
            )
            config.addStreamMetadata(_STREAM, (METADATA_KEY, metadata.to_json()))
            self._writer = dv.io.MonoCameraWriter(str(self._tmp_path), config)
        except RuntimeError as exc:
            raise RecordingError(f"{self.path}: cannot create AEDAT4 file ({dv_message(exc)})") from None
        self._dv = dv

    def _write(self, events: np.ndarray) -> None:
        dv = self._dv
        for start in range(0, events.size, _PACKET_EVENTS):
            part = events[start : start + _PACKET_EVENTS]
            store = dv.EventStore()
            push = store.push_back
            # Tuples through push_back are the fastest route the binding offers (no numpy constructor).
            for ev in zip(
                part["t"].tolist(),
                part["x"].tolist(),
                part["y"].tolist(),
                (part["p"] > 0).tolist(),
                strict=True,
            ):
                push(ev)
            try:
                self._writer.writeEvents(store, _STREAM)
            except RuntimeError as exc:
                raise RecordingError(
                    f"{self.path}: dv-processing refused the events ({dv_message(exc)})"
                ) from None

    def _finish(self) -> None:
        # dv-processing writes on a background thread and flushes when the writer is destroyed; dropping
        # the only reference does that now rather than at some later garbage collection.
        self._writer = None

    def _discard(self) -> None:
        self._writer = None
