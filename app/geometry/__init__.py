"""Pure NumPy geometry: rigid transforms, Euler ZYX angles, registration, boxes."""
