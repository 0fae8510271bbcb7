"""`python -m pipeline.cli`: the `timbrel` command."""

import sys

from pipeline.cli import main

sys.exit(main())
