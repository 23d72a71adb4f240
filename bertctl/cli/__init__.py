"""The command line: parses, calls one library function, renders."""

from bertctl.cli.app import app, main

__all__ = ["app", "main"]
