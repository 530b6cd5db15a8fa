"""The process kit: what every real-time process needs around the pure core.

Zenoh sessions and their flags, loop pacing, real-time scheduling, graceful shutdown, clock
synchronisation, rate-limited logs, the wait for the recorder at the end of a run, the station
loop shared by master and slave, and small output helpers (progress, run folders, TOML).
May import ``wavetele.common`` and, for that station loop, the pure station modules
(``wavetele.master.station``, ``wavetele.slave.station``).
"""
