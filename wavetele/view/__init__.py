"""The live view: a session's batched telemetry, decimated, on a Foxglove WebSocket server (``wavetele view``).

``feed`` turns what the recorder hears into the messages the view publishes (no I/O);
``server`` is the process: Zenoh in, ``foxglove-sdk``'s WebSocket server out.
"""
