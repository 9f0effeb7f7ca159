"""Calibration, validation and diagnosis against measured data: the measurement-set format
(:mod:`.data`), the virtual experiments (:mod:`.experiments`), model vs data (:mod:`.validate`), parameter
fits (:mod:`.calibrate`), what the model gets wrong (:mod:`.diagnose`) and the CLI's functions (:mod:`.commands`)."""
