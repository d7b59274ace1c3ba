"""`python -m lidarcap`: the same command as `lidarcap`."""

import sys

from lidarcap.cli import main

sys.exit(main())
