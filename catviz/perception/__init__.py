"""Frozen per-frame perception: encoders (DINOv3, lite) and terrain segmenters (CLIPSeg, lite)."""
