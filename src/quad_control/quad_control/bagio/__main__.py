"""``python -m quad_control.bagio``: the bag command line (:mod:`quad_control.bagio.cli`)."""

import sys

from quad_control.bagio.cli import main

sys.exit(main())
