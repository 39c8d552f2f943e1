"""Smooth pose and orientation planning with Euler-parameter cubic splines."""
