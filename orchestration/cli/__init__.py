"""The ``robocosim`` command line: one module per subcommand."""
