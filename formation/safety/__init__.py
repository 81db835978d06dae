"""CBF safety filter for double-integrator robots (method-notes §A, ref. [22] Sect. IV)."""
