"""``python -m cevkf`` runs the command line."""

import sys

from cevkf.cli import main

sys.exit(main())
