"""The one exceptions module of tfa-swarm.

Every error a user can cause carries a message meant for that user; the command line prints
``str(error)`` and exits non-zero without a traceback for any ``TfaError``.

Hierarchy::

    TfaError                      base of everything we raise on purpose
    ├── ProtocolError             a wire message is malformed, out of range or of another version
    ├── ConfigError               a scenario, profile or option is wrong (names file, key and why)
    ├── SimulationError           the batch simulator met an impossible state (e.g. NaN positions)
    ├── RecordingError            an MCAP file is missing, foreign, or cannot be written
    └── LaunchError               a process of a swarm could not be started or became unready
"""

from __future__ import annotations


class TfaError(Exception):
    """Base class of all errors tfa-swarm raises on purpose."""


class ProtocolError(TfaError):
    """A message on the wire breaks the contract in ``protocol/README.md``.

    Attributes:
        reason: A short machine-friendly reason (e.g. ``"bad-version"``), used to count rejections.
    """

    def __init__(self, reason: str, detail: str) -> None:
        super().__init__(f"{reason}: {detail}")
        self.reason = reason
        self.detail = detail


class ConfigError(TfaError):
    """A configuration (scenario file, ``--set`` override, Zenoh profile, flag) is invalid."""


class SimulationError(TfaError):
    """The simulator cannot continue (e.g. a position became NaN)."""


class RecordingError(TfaError):
    """An MCAP recording cannot be read or written."""


class LaunchError(TfaError):
    """A swarm process failed to start, to become ready, or to stop cleanly."""
