"""`python -m lidarcap.cli`, the form torchrun needs (`torchrun ... -m lidarcap.cli train`)."""

import sys

from lidarcap.cli import main

sys.exit(main())
