"""Studies against measured data: the track operator and the seed study."""
