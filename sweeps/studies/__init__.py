"""Calibration, validation and diagnosis against measured data: the measurement-set format
(:mod:`.data`), the virtual experiments (:mod:`.experiments`), model vs data (:mod:`.validate`), parameter
fits (:mod:`.calibrate`), what the model gets wrong (:mod:`.diagnose`: features :mod:`.features`, design
:mod:`.sampling`, emulator :mod:`.emulator`, model choice :mod:`.selection`), its error rates
(:mod:`.selftest` on the layout of :mod:`.blindset`) and the CLI's functions (:mod:`.commands`)."""
