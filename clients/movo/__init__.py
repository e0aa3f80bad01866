"""GenMOS client for the movo."""
