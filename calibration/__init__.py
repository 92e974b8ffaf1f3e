"""Calibration procedures: camera intrinsics, camera-to-table pose, projector map, pan-tilt lamp.

The fitting functions take detections or plain callables ("show this pattern",
"set pan/tilt", "grab a frame"), so the same code runs on the twin, on an image
folder or on the live hardware.
"""
