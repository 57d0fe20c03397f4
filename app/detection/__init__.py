"""Object detection on robots' frames: the worker-PPE detector (Ultralytics YOLO), its training and its worker."""
