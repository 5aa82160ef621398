"""``python -m pipeline.warehouse check|refresh [ROOT]|test [ROOT]``."""

import sys

from pipeline.warehouse import main

sys.exit(main())
