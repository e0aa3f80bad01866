"""GenMOS client for the spot."""
