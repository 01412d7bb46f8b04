"""Layer 2, the team view: one team of a two-team game as a Gymnasium env, its opponents, snapshots and matches.

:mod:`~selfplay.teamview.team_env` (the super-agent env) and :mod:`~selfplay.teamview.team_vec_env` (many arenas
at once), :mod:`~selfplay.teamview.opponents` (frozen policies and scripted teams), :mod:`~selfplay.teamview.snapshots`
(the snapshot format), :mod:`~selfplay.teamview.match` (one match, the one episode loop),
:mod:`~selfplay.teamview.training` (a team's training env and its :class:`~selfplay.teamview.training.TrainingConfig`),
:mod:`~selfplay.teamview.action_prior` (a learner's action as a residual over a scripted team),
:mod:`~selfplay.teamview.seeding` (derived seeds) and :mod:`~selfplay.teamview.independent` (the per-drone
baseline). It imports the scenarios and the environments below it and never the league or the analysis above it.
"""
