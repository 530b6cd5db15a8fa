"""Benchmarks and soaks: ``wavetele bench`` (tables and JSON) and ``wavetele soak``.

Tools at the top of the stack: may import every layer below the CLI.
"""
