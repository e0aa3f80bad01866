"""GenMOS client for the ur5e."""
