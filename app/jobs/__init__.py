"""Background jobs: IFC import, calibration, plan generation, reports."""
