"""Control: MPPI (paper eq. 1-2) on learned or surveyed cost maps, with bicycle or AutoRally NN dynamics."""
