"""Sync: one trustworthy pose per camera frame, in the survey's ``map`` frame (``costmap-data sync``).

Modules: :mod:`~costmap_data.sync.interp` (Hermite/slerp interpolation, no extrapolation, time jumps),
:mod:`~costmap_data.sync.align` (GPS → map, odom → map rigid fit and its refusal),
:mod:`~costmap_data.sync.filter` (GPS + IMU Kalman/RTS fusion without a state estimate),
:mod:`~costmap_data.sync.refine` (GPS-aided position and gyro/GPS-course-aided attitude of a state estimate),
:mod:`~costmap_data.sync.offset` (camera offset from image motion vs the camera's pan rate),
:mod:`~costmap_data.sync.flags` (usable / reason codes), :mod:`~costmap_data.sync.sources` (the run's pose track),
:mod:`~costmap_data.sync.sync` (the stage: :func:`~costmap_data.sync.sync.sync`), :mod:`~costmap_data.sync.plot`.
Importing this package imports nothing heavy.
"""
