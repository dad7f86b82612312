"""What a run writes: its folder (``folder``) and its result tables (``tables``)."""
