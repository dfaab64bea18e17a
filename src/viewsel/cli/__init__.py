"""viewsel's command-line interface (typer)."""
