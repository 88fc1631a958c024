"""Mesh helpers, discrete derivative operators on planar triangulations, member frames."""
