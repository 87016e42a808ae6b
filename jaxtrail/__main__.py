"""``python -m jaxtrail``: the same command line as ``jaxtrail``."""

import sys

from jaxtrail.cli import main

sys.exit(main())
