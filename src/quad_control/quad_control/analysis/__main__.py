"""``python -m quad_control.analysis`` = ``quad-analyze``."""

import sys

from quad_control.analysis.cli import main

sys.exit(main())
