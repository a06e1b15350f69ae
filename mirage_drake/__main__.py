"""``python -m mirage_drake`` runs the ``mirage`` command line."""

import sys

from mirage_drake.cli.main import main

sys.exit(main())
