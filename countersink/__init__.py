"""countersink: event-camera inspection of countersinks (simulator, formats, inspection core)."""

from countersink.events import EVENT_DTYPE, EventValidationError, make_events, validate_events

__all__ = ["EVENT_DTYPE", "EventValidationError", "make_events", "validate_events"]
__version__ = "0.1.0"
