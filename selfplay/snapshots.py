"""Short name of the snapshot functions: ``selfplay.snapshots.list(run_dir)``, ``selfplay.snapshots.load(run_dir,
team, round="latest")`` and ``python -m selfplay.snapshots list|export ...`` (the same as ``selfplay snapshots``).
It sits outside the layers and nothing imports it."""

from __future__ import annotations

import sys

from selfplay.teamview.opponents import load_snapshot as load
from selfplay.teamview.snapshots import *  # noqa: F401,F403
from selfplay.teamview.snapshots import __all__ as _team_view_names
from selfplay.teamview.snapshots import list, main  # noqa: A004  (``list`` is the notebook API's name)

__all__ = [*_team_view_names, "list", "load"]

if __name__ == "__main__":
    sys.exit(main())
