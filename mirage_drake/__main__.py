"""``python -m mirage_drake`` runs the ``mirage`` command line."""

import sys

from mirage_drake.cli import main

sys.exit(main())
