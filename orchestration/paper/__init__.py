"""The paper's system: scenario, wiring of the two FMUs, monolithic reference, sampled loop,
metrics and figures. The FMU adapters (``adapters/``) are the FMUs' slave scripts."""
