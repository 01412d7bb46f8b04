"""Self-play for two-team games, built for the UAV confrontation of SPEC.md.

The folders are the layers; each imports only the ones below it (``tests/test_layout.py`` checks it):

1. :mod:`envs` (beside this package): the UAV physics and its PettingZoo env;
2. :mod:`selfplay.teamview`: one team as a Gymnasium env, opponents, snapshots;
3. :mod:`selfplay.league`: semi-static and simultaneous self-play, SPEC §9 metrics;
4. :mod:`selfplay.analysis`: the paper's grid, reports, figures, replays, evaluation.

:mod:`selfplay.cli` (the ``selfplay`` command, ``python -m selfplay``) sits above them all.
"""
