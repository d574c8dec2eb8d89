"""`python -m codesign` is the `dogger` command (for machines where the package is not installed)."""

from codesign.cli import main

main()
