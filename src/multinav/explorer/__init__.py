"""The episode and attention explorer: ``multinav explore`` serves it, the report exports it.

- :mod:`~multinav.explorer.scenes`: scenes as JSON, checked before any work;
- :mod:`~multinav.explorer.catalog`: the scenario sets and controllers a run has;
- :mod:`~multinav.explorer.playback`: an episode, or one edited state, through the evaluator's
  own :func:`~multinav.evaluation.closed_loop.rollout`, metrics and policies;
- :mod:`~multinav.explorer.server`: the page and its JSON API on 127.0.0.1 (standard library);
- :mod:`~multinav.explorer.export`: the same page, self-contained, with episodes built in.
"""
