"""The application on top of the engine: one exchanger run (:mod:`.run`), design sweeps (:mod:`.design`,
:mod:`.beverloo`), the bench (:mod:`.bench`), studies against measured data (:mod:`.studies`) and the
``tdem`` command line (:mod:`.cli`)."""
