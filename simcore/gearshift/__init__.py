"""Gear-shifting models: the R83 manual schedule (in ``simcore.cycles``) and calibrated automatic models."""
