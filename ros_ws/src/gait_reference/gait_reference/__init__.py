"""Analytic ballistic step reference (linearised BVP in normal coordinates) and its node."""
