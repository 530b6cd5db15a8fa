"""The live stack's orchestration: ``wavetele run`` (recorder, netem, slave, master as processes) and the router.

May import the processes' packages, the recording and analysis layers, the kit and ``common``.
"""
