"""`python -m deepga_cli` runs the CLI."""

from deepga_cli.cli.main import main

main()
