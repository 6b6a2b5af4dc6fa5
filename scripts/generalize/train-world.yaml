# make generalize: the randomised training worlds (SynthConfig fields; the Makefile sets runs, duration, rate, size)
tracks: random            # one procedural track and scenery per run, surveys in OUT/survey/<run>/
track_lap_range: [50.0, 200.0]
track_width_range: [1.8, 5.0]
harder: true              # varied surfaces/boundaries/scenery, shadows, blur, drift, lens dirt, pitch, mount, survey error, undulation
direction: random
speed_range: [3.0, 8.0]
