"""A two-mass oscillator as two FMUs, with the analytical stability limit of its coupling
(the study engine's test system)."""
