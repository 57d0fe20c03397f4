"""Live updates for dashboards: robot poses, tag poses, detections, item statuses, run progress."""
