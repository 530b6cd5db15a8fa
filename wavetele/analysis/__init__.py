"""Analysis of recordings: ``info``, ``analyze`` (metrics, re-identification, plots), ``export`` (CSV, Foxglove).

May import ``wavetele.recording``, ``wavetele.kit`` and ``wavetele.common``.
"""
