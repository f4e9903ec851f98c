"""``python -m zspuffin``: the command line (``zspuffin --help``)."""

import sys

from .app.cli import main

sys.exit(main())
