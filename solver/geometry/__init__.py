"""Rigid-body geometry: rotations (thesis App. A), tolerances and features."""
