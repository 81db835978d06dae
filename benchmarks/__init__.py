"""Performance benchmarks (not timed tests); ``harness bench`` prints a table and writes JSON."""
