"""Headless drawing of recorded trajectories."""
