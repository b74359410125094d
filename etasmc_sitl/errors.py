"""The project's exceptions: one root, a few kinds. Messages say what was wrong, the value, and what is accepted."""


class EtasmcError(Exception):
    """Root of every error this package raises on purpose."""


class ConfigError(EtasmcError, ValueError):
    """A configuration (scenario, mission, wind table, aircraft) is malformed or out of range."""


class GraphError(ConfigError):
    """A communication graph is malformed or the leader does not reach every follower."""


class PlantError(EtasmcError):
    """The simulated vehicle cannot be built or stepped as asked."""


class LinkError(EtasmcError):
    """A MAVLink / MAVSDK link failed: timeout, refusal, loss of a vehicle."""


class RecordError(EtasmcError, ValueError):
    """A run-folder file's columns do not match the data dictionary (`etasmc_sitl.runlog.dictionary`)."""
