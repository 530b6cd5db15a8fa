"""Simulation: the deterministic lockstep simulator and the ``sim`` and ``scenario`` commands.

The lockstep loop steps the same station code the real-time processes run (``wavetele.master``,
``wavetele.slave``); only the transport differs. May import the stations, the kit and ``common``.
"""
