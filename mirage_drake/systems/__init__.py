"""The Drake systems of MIRAGE, one per file."""
