"""BIM-driven inspection missions, detections, item statuses and reports."""
