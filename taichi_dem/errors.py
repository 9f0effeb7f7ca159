"""Exceptions raised by the engine."""


class SimulationError(RuntimeError):
    """A run cannot continue: NaN state, an escaped particle, or a buffer that overflowed."""


class ConfigError(ValueError):
    """Invalid input: the message names the parameter and the limit it broke."""
