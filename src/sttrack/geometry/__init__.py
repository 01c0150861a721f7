"""Geometry: SE(3)/SE(2) transforms of boxes and motion states, heading wrap, rotated IoU."""
