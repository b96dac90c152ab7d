"""Domain exceptions. Each subclasses the builtin it refines, so callers may catch either."""


class ConfigError(ValueError):
    """A configuration value is missing, of the wrong shape, non-finite or out of range.

    The message names the offending field (dotted path) and the value.
    """


class SingularityError(ArithmeticError):
    """A kinematic map is singular at the requested point (Euler pitch at ±90°, degenerate arm)."""


class ContractError(ValueError):
    """A payload does not decode: wrong version, wrong size, non-finite content or a field out of range."""
