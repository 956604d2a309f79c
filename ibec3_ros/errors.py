"""Exceptions of ibec3_ros, one small hierarchy for the whole package."""

from __future__ import annotations


class Ibec3Error(Exception):
    """Base class of every error ibec3_ros raises on purpose."""


class ArgumentError(Ibec3Error, ValueError):
    """An argument outside what a function accepts: an unknown model, preset or objective,
    a window length that is not positive, cameras of different sizes."""


class EventDataError(Ibec3Error, ValueError):
    """Event data that cannot be used: wrong shapes, bad timestamps, out-of-sensor pixels."""


class DecodeError(Ibec3Error, ValueError):
    """A message payload that cannot be decoded (truncated, garbage, unknown encoding).

    ``reason`` is a short fixed text for counting such messages by kind (the message
    itself may carry numbers that differ from one message to the next).
    """

    def __init__(self, message: str, reason: str | None = None) -> None:
        super().__init__(message)
        self.reason = reason


class BagError(Ibec3Error):
    """A bag that cannot be read, or holds no usable event topic."""


class RecordingError(Ibec3Error):
    """A recording that cannot be read: of no supported kind, or damaged."""


class CalibrationError(Ibec3Error):
    """A calibration that cannot be computed: too few views, too little coverage, divergence.

    ``details``: what was counted on the way (windows, rejections by reason, views), for
    the user to see why.
    """

    def __init__(self, message: str, details: dict | None = None) -> None:
        super().__init__(message)
        self.details = dict(details or {})


class CameraInfoError(Ibec3Error, ValueError):
    """A camera_info YAML file that cannot be read or written."""


class ConfigError(Ibec3Error, ValueError):
    """A parameter value outside its documented range, or an unknown parameter."""
