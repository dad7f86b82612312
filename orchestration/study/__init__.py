"""Step-size sensitivity studies on the master's public API (issue 6; under construction)."""
