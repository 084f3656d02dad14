"""The project's exception tree. Every CLI catches :class:`TeleopError` and prints
``Type: message`` before exiting with status 1.

    TeleopError                 base of everything this project raises on purpose
    ├── ConfigError             bad configuration (names the field and the bad value)
    ├── WireError               a message that cannot be decoded (counted and dropped)
    ├── TransportError          the transport could not be opened or used
    ├── SceneError              a scene file that cannot be loaded
    ├── ProfileError            an unknown or malformed link profile or trace
    └── DeviceError             a haptic device or robot driver failed
"""

from __future__ import annotations


class TeleopError(Exception):
    """Base of every error this project raises on purpose."""


class ConfigError(TeleopError):
    """Invalid configuration. The message names the field and quotes the bad value."""


class WireError(TeleopError):
    """A message that cannot be decoded: wrong length, version, kind, non-finite or
    out-of-range values. Receivers count these and drop the message."""


class TransportError(TeleopError):
    """The transport could not be opened, or a key/endpoint is invalid."""


class SceneError(TeleopError):
    """A scene description that cannot be loaded (missing file, bad motion law, ...)."""


class ProfileError(TeleopError):
    """An unknown or malformed link profile, or an unparsable trace file."""


class DeviceError(TeleopError):
    """A haptic device or robot driver failed."""
