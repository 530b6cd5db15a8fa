"""Recording: the MCAP layout, our chunked writer, the reader API, the recorder process, recover and replay.

May import ``wavetele.kit`` and ``wavetele.common``; nothing here knows a station or netem.
"""
