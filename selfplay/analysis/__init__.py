"""Layer 4, the analysis: experiments and what is read off them.

:mod:`~selfplay.analysis.compare` (the paper's grid of league runs), :mod:`~selfplay.analysis.report`
(tables beside the paper's), :mod:`~selfplay.analysis.strength` (the report's strength section),
:mod:`~selfplay.analysis.ratings` (cross-play tournaments), :mod:`~selfplay.analysis.figures`,
:mod:`~selfplay.analysis.replay` (recorded matches, GIF / MP4) and :mod:`~selfplay.analysis.evaluation` (matchups
with confidence intervals). It may import every layer below it; nothing below imports it.
"""
