"""``python -m redham``: the same command line as the ``redham`` script."""
import sys

from redham.harness.cli import main

sys.exit(main())
