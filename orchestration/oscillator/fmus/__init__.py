"""The oscillator FMUs' slave scripts."""
