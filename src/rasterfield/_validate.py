"""The error of a bad configuration and the checks of single values, shared by the config and
the criteria modules (which declare their own keys)."""

from __future__ import annotations

import math


class ConfigError(ValueError):
    """A configuration that cannot be used; the message names the file and the key."""


LARGEST = 1e12
"""Largest magnitude of any number in a config: far beyond any length on Earth in metres, and
small enough that cell counts and float32 grids cannot overflow."""


def check_string(v, key, where):
    """``v`` as a non-empty string, else ConfigError naming ``where`` and ``key``."""
    if not isinstance(v, str) or not v:
        raise ConfigError(f"{where}: {key} must be a non-empty string, got {v!r}")
    return v


def check_number(v, key, where, positive=False, minimum=None):
    """``v`` as a finite float of magnitude <= :data:`LARGEST`, else ConfigError."""
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise ConfigError(f"{where}: {key} must be a finite number, got {v!r}")
    if abs(v) > LARGEST:
        raise ConfigError(f"{where}: {key} = {v!r} is out of range (|value| <= {LARGEST:g})")
    if positive and v <= 0:
        raise ConfigError(f"{where}: {key} must be > 0, got {v}")
    if minimum is not None and v < minimum:
        raise ConfigError(f"{where}: {key} must be >= {minimum}, got {v}")
    return float(v)
