"""The version of rrc (the package metadata reads it from here too)."""

__version__ = "0.2.0"
