"""Errors raised by the ROS-free core.

Modelled on python-control's exceptions: every error subclasses a builtin (ValueError), and
its message states what was wrong, the value received and what was expected.
"""


class ParameterError(ValueError):
    """A physical parameter is missing, of the wrong type or outside its allowed range."""


class ProfileError(ValueError):
    """A soil-profile file or one of its entries is invalid (names file, profile and key)."""
