"""``python -m cartpole_mj.cli``."""

import sys

from cartpole_mj.cli import main

sys.exit(main())
