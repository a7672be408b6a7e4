"""``python -m cartpole_mj.cli``."""

import sys

from . import main

sys.exit(main())
