"""``python -m ratetable.cli``: the ``ratetable`` command."""

import sys

from ratetable.cli import main

sys.exit(main())
