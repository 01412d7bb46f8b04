"""``python -m selfplay``: the ``selfplay`` command (:func:`selfplay.cli.main`)."""

import sys

from selfplay.cli import main

sys.exit(main())
