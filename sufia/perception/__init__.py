"""Perception modules: RGB-D frames to object poses."""
