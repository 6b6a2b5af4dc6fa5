"""Command-line interface: argument parsing and error mapping only; the work is in the stage packages."""
