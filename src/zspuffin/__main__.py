"""``python -m zspuffin``: the command line (``zspuffin --help``)."""

import sys

from .cli import main

sys.exit(main())
