"""``python -m benchmarks.figures``: Figures 3-9 (and every module of ``FIGURE_MODULES``)."""

import sys

from benchmarks.figures import main

sys.exit(main())
