"""One module per CLI subcommand (discovered by strokelab.cli)."""
