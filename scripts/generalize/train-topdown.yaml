# make generalize: the top-down network for unseen tracks (TrainConfig fields; the Makefile sets target and preset).
# Measured on the shrunk 16-world set (BENCHMARKS.md "generalize"): both help the val score on unseen val tracks.
ground_warp: true   # stem features resampled onto the top-down grid through the labels' calibration
flip: 0.5           # mirror-image worlds: image reflected about the principal point, target mirrored
