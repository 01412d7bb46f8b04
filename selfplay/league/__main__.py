"""``python -m selfplay.league``: the league's command line (:func:`selfplay.league.cli.main`)."""

import sys

from selfplay.league.cli import main

sys.exit(main(prog="python -m selfplay.league"))
