"""Geometry: rigid transforms, camera projection and trajectory footprints."""
