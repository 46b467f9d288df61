"""co2ta: the type-approval service around simcore."""

__version__ = "0.1.0"
