"""Server error codes (PROTOCOL.md §6) as Python exceptions."""

from __future__ import annotations


class FleetsimError(Exception):
    """An error reply or event from a fleetsim server; `code` is its stable error code."""

    code: str = "internal"

    def __init__(self, message: str, code: str | None = None):
        super().__init__(f"{code or self.code}: {message}")
        if code is not None:
            self.code = code
        self.message = message


class NoServerError(TimeoutError):
    """No fleetsim server of the world answered in time."""


def _error(name: str, code: str, doc: str) -> type:
    return type(name, (FleetsimError,), {"code": code, "__doc__": doc})


MalformedError = _error("MalformedError", "malformed", "The payload is not valid JSON.")
SchemaError = _error("SchemaError", "schema", "Valid JSON, but not the expected message.")
UnknownFieldError = _error("UnknownFieldError", "unknown_field", "A field the protocol does not know.")
NonFiniteError = _error("NonFiniteError", "non_finite", "A NaN or infinite number.")
OutOfRangeError = _error("OutOfRangeError", "out_of_range", "A finite number outside its range.")
InvalidIdError = _error("InvalidIdError", "invalid_id", "An id outside [A-Za-z0-9_.-], 1 to 64 characters.")
UnknownRobotError = _error("UnknownRobotError", "unknown_robot", "No robot with that id.")
DuplicateIdError = _error("DuplicateIdError", "duplicate_id", "A robot with that id exists.")
WrongDriveError = _error("WrongDriveError", "wrong_drive", "A native command for another drive type.")
UnknownServerError = _error("UnknownServerError", "unknown_server", "A spawn names no serving server.")
WrongModeError = _error("WrongModeError", "wrong_mode", "Not valid in the current clock mode.")
BadKeyError = _error("BadKeyError", "bad_key", "A put on a key whose robot chunk is no id.")
NoOdometryError = _error("NoOdometryError", "no_odometry", "The robot has no odometry.")
TooLargeError = _error("TooLargeError", "too_large", "Above a documented limit (PROTOCOL.md §9).")
NotControllerError = _error("NotControllerError", "not_controller", "Another session controls the robot.")
OccupiedError = _error("OccupiedError", "occupied", "A spawn would overlap an obstacle or a robot.")
InternalError = _error("InternalError", "internal", "The server failed; the request may be retried.")

BY_CODE: dict[str, type] = {
    cls.code: cls
    for cls in (MalformedError, SchemaError, UnknownFieldError, NonFiniteError, OutOfRangeError,
                InvalidIdError, UnknownRobotError, DuplicateIdError, WrongDriveError,
                UnknownServerError, WrongModeError, BadKeyError, NoOdometryError, TooLargeError,
                NotControllerError, OccupiedError, InternalError)
}


def from_reply(error: dict) -> FleetsimError:
    """The exception for an error payload `{"code": …, "message": …}`."""
    code = str(error.get("code", "internal"))
    cls = BY_CODE.get(code, FleetsimError)
    return cls(str(error.get("message", "")), code=code)


def from_event(event: dict) -> FleetsimError:
    """The exception for an `error` event (a refused command put), with the event's
    `robot` and `key` as attributes of the same names (None when absent)."""
    e = from_reply(event)
    e.robot = event.get("robot")
    e.key = event.get("key")
    return e
