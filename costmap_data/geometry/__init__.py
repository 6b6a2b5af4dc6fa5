"""Frames, rotations, the camera model, the rig, ground-plane homographies and the top-down grid.

Submodules are imported explicitly (``from costmap_data.geometry.camera import CameraModel``); this package
file stays empty of heavy imports so the CLI starts fast.
"""
