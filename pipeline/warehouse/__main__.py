"""``python -m pipeline.warehouse generate|check|refresh [ROOT]|test [ROOT]``."""

import sys

from pipeline.warehouse import main

sys.exit(main())
