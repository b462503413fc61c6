"""Live: streaming estimation, sources and outputs."""
