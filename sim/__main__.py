"""`python -m sim WORLD ...`: the same as `python -m sim.run`."""

import sys

from sim.run import main

sys.exit(main())
