"""sttrack: stateful 3D multi-object tracking (STT), Kalman-filter baselines and stateful metrics."""

__version__ = "0.1.0"
