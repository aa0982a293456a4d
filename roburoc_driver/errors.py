"""One exception tree for the whole project.

Library code raises these; only the command line turns them into exit codes.
"""


class RoburocError(Exception):
    """Base of every error roburoc raises on purpose."""


class ConfigError(RoburocError):
    """A parameter file, scene, path or option is malformed."""


class ProtocolError(RoburocError):
    """An EDS file or a frame does not match the protocol."""


class EncodeError(ProtocolError):
    """A value does not fit the object it is written to (strict encoding)."""


class BusError(RoburocError):
    """The CAN bus could not be opened or used."""


class NetworkError(RoburocError):
    """A node did not boot, answer or identify as expected."""
