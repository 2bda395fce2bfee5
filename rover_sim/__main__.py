"""``python -m rover_sim`` is the ``rover-sim`` command."""

import sys

from rover_sim.cli import main

sys.exit(main())
