"""The AgileX Scout 2.0, the second paper's mobile robot: its skid-steer drive and its planar lidar (pure)."""
