"""System descriptions: FMU instances and connections (``model``), TOML/JSON files (``files``)
and SSP archives (``ssp``)."""
