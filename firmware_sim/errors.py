"""The simulator's named exceptions; the CLI turns each into a one-line error and exit 2."""


class FirmwareSimError(Exception):
    """Base of every error the simulator raises on purpose."""


class ConfigError(FirmwareSimError, ValueError):
    """A bad argument: unknown mission, impossible motor set, out-of-range value."""


class SimulationError(FirmwareSimError, RuntimeError):
    """JSBSim refused or stopped."""
