"""Event batches: the one in-memory representation of event-camera data.

An event batch is a structured numpy array of dtype :data:`EVENT_DTYPE`:

====  ========  ==========================================================
t     int64     timestamp, microseconds (sensor clock)
x     uint16    column, pixels, 0 <= x < width
y     uint16    row, pixels, 0 <= y < height
p     int8      polarity, +1 (brightness increase, ON) or -1 (decrease, OFF)
====  ========  ==========================================================

Every reader in :mod:`countersink.io` yields batches of this dtype and every writer takes them, so
code downstream never deals with a vendor layout.
"""

from __future__ import annotations

import numpy as np

EVENT_DTYPE = np.dtype([("t", "<i8"), ("x", "<u2"), ("y", "<u2"), ("p", "i1")])


class EventValidationError(ValueError):
    """An event batch breaks an invariant (coordinates, polarity, timestamp order)."""


def make_events(t_us, x, y, p) -> np.ndarray:
    """Build an event batch from four equally long arrays.

    Parameters
    ----------
    t_us : array_like of int
        Timestamps in microseconds.
    x, y : array_like of int
        Pixel column and row.
    p : array_like
        Polarity; any of {+1, -1}, {1, 0} or booleans (True = ON) is accepted and stored as +1/-1.

    Returns
    -------
    numpy.ndarray
        Structured array of dtype :data:`EVENT_DTYPE`.
    """
    t_us = np.asarray(t_us)
    n = t_us.shape[0]
    arrays = {"x": np.asarray(x), "y": np.asarray(y), "p": np.asarray(p)}
    for name, arr in arrays.items():
        if arr.shape != (n,):
            raise EventValidationError(f"field {name!r} has shape {arr.shape}, expected ({n},) like 't'")
    out = np.empty(n, dtype=EVENT_DTYPE)
    out["t"] = t_us
    for name in ("x", "y"):
        arr = arrays[name]
        if n and (arr.min() < 0 or arr.max() > np.iinfo(np.uint16).max):
            raise EventValidationError(f"field {name!r} has values outside 0..65535")
        out[name] = arr
    out["p"] = polarity_to_signed(arrays["p"])
    return out


def polarity_to_signed(p: np.ndarray) -> np.ndarray:
    """Map a polarity array in any common convention to int8 +1/-1.

    ``bool`` and {0, 1} arrays map 1/True -> +1 and 0/False -> -1; arrays already in {-1, +1} pass.
    Anything else raises :class:`EventValidationError`.
    """
    p = np.asarray(p)
    if p.dtype == np.bool_:
        return np.where(p, 1, -1).astype(np.int8)
    if p.size == 0:
        return p.astype(np.int8)
    values = np.unique(p)
    if np.all(np.isin(values, (-1, 1))):
        return p.astype(np.int8)
    if np.all(np.isin(values, (0, 1))):
        return np.where(p > 0, 1, -1).astype(np.int8)
    raise EventValidationError(f"polarity values {values[:5].tolist()} are neither +1/-1 nor 1/0")


def validate_events(
    events: np.ndarray,
    width: int,
    height: int,
    *,
    require_sorted: bool = True,
    where: str = "event batch",
) -> None:
    """Check an event batch against the sensor geometry and ordering rules.

    Parameters
    ----------
    events : numpy.ndarray
        Batch of dtype :data:`EVENT_DTYPE`.
    width, height : int
        Sensor resolution in pixels.
    require_sorted : bool
        If True, timestamps must be non-decreasing (the order a sensor reads events out).
    where : str
        Name of the batch's origin (file, packet), used in error messages.

    Raises
    ------
    EventValidationError
        Naming the first offending event by index and the broken rule.
    """
    if not isinstance(events, np.ndarray) or events.dtype != EVENT_DTYPE:
        dtype = getattr(events, "dtype", type(events).__name__)
        raise EventValidationError(f"{where}: expected dtype {EVENT_DTYPE}, got {dtype}")
    if events.size == 0:
        return
    for field, limit in (("x", width), ("y", height)):
        bad = np.flatnonzero(events[field] >= limit)
        if bad.size:
            i = int(bad[0])
            raise EventValidationError(
                f"{where}: event {i} has {field}={int(events[field][i])} outside the sensor "
                f"(0..{limit - 1}); {bad.size} such events"
            )
    bad = np.flatnonzero((events["p"] != 1) & (events["p"] != -1))
    if bad.size:
        i = int(bad[0])
        raise EventValidationError(f"{where}: event {i} has polarity {int(events['p'][i])}, not +1/-1")
    if require_sorted:
        back = np.flatnonzero(np.diff(events["t"]) < 0)
        if back.size:
            i = int(back[0]) + 1
            raise EventValidationError(
                f"{where}: timestamps go backwards at event {i} "
                f"({int(events['t'][i - 1])} us -> {int(events['t'][i])} us); {back.size} such steps"
            )


def sort_events(events: np.ndarray) -> np.ndarray:
    """Return the batch ordered by timestamp (stable, so equal timestamps keep their order)."""
    return events[np.argsort(events["t"], kind="stable")]


def concatenate(batches: list[np.ndarray]) -> np.ndarray:
    """Concatenate event batches (an empty list gives an empty batch)."""
    if not batches:
        return np.empty(0, dtype=EVENT_DTYPE)
    return np.concatenate(batches).astype(EVENT_DTYPE, copy=False)


def time_slices(events: np.ndarray, t_start_us: int, t_stop_us: int) -> np.ndarray:
    """Events with ``t_start_us <= t < t_stop_us`` of a time-sorted batch (a view, no copy)."""
    lo, hi = np.searchsorted(events["t"], [t_start_us, t_stop_us], side="left")
    return events[lo:hi]
