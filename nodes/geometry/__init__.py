"""Mesh helpers and discrete derivative operators on planar triangulations."""
