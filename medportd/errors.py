"""The MedportError hierarchy.

Set-up errors (`ConfigError`, `RealtimeSetupError`, device set-up failures) carry a message that
says what to do about them. Run-time problems inside a tick are not exceptions that leave the
tick: stages return status enums and count what they dropped; see DESIGN.md §8.
"""


class MedportError(Exception):
    """Base class of every error medportd raises on purpose."""


class ConfigError(MedportError):
    """The configuration is invalid. The message names the file, line and dotted key."""


class SetupError(MedportError):
    """A resource the daemon needs at start-up (a file, a socket) could not be set up. The
    message names the config key that points at it."""


class RealtimeSetupError(MedportError):
    """Real-time set-up (SCHED_FIFO, mlockall, affinity) failed. The message says which rlimit,
    capability or unit setting is missing."""


class DeviceError(MedportError):
    """A device could not be opened or set up, or its link failed."""


class ProtocolError(DeviceError):
    """The peer spoke something other than the protocol expects (during set-up)."""


class DeviceTimeout(DeviceError):
    """A bounded wait for a device during set-up ran out."""
