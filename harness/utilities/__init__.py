"""Same module and function names as ``rps.utilities`` (V1 names, V2 names as aliases)."""
