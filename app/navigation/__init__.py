"""Navigation for the mobile robot: occupancy grids, their inflation, global planning and local control (pure)."""
