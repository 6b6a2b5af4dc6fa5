# make generalize: runs on a held-out survey (SynthConfig fields; the survey comes from --track)
tracks: builtin
harder: true              # the same harder camera and conditions as training, on a track no training world used
direction: alternate
speed_range: [3.0, 8.0]
