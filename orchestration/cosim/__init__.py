"""The co-simulation master: exact time grid, coupling plan, fixed-step and adaptive algorithms,
recording, run control. It knows FMI, not robots."""
