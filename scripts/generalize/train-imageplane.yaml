# make generalize: the image-plane network (TrainConfig fields; the Makefile sets target and preset).
flip: 0.5           # mirror-image worlds, as for the top-down network (ground_warp is top-down only)
