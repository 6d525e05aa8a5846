"""``python -m sim_bridge``: the same as the ``sim-bridge`` console script."""

import sys

from sim_bridge.cli import main

sys.exit(main())
