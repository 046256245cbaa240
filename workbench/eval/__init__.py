"""Evaluation: the paper's protocol (Tables I/II), step-height sweep, hidden-state probes, blind-spot statistics.

Modules: ``protocol`` (rollouts, ``EvalSettings``, ``run_protocol``, ``quick_eval``), ``tables`` (aggregation, Wilson
intervals, writers, the paper's numbers), ``sweep``, ``probes`` (pure numpy probe/PCA functions), ``probe_run``
(recording and scoring probes over rollouts) and ``cli`` (``go2-workbench eval``).
"""

from workbench.eval.protocol import EvalResult, EvalSettings, EpisodeRecord, quick_eval, run_protocol

__all__ = ["EvalResult", "EvalSettings", "EpisodeRecord", "quick_eval", "run_protocol"]
