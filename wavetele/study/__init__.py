"""Research on top of the simulator: studies (grids of runs and their report), the paper's figures, σ tuning.

May import ``wavetele.sim``, ``wavetele.analysis``, ``wavetele.kit`` and ``wavetele.common``.
"""
