"""FMUs: build (``build``), read their model descriptions (``inspect``) and instantiate them
(``instance``)."""
