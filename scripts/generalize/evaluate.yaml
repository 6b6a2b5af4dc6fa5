# make generalize: held-out evaluation settings. The runs are logged at 10 Hz, so a bootstrap block of 25 frames
# spans 2.5 s, as the default 100 frames do at 40 Hz (and 400 scored frames still give the 5 blocks an interval needs).
bootstrap_block: 25
