"""``python -m bertctl``."""

from bertctl.cli import main

main()
