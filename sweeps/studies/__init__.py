"""Studies against measured data: noise model, design, emulator, model choice and the self-test of diagnosis."""
