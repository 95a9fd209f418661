"""Capture and files: MCAP writing and reading, importers, hardware capture (comes with the logger issue)."""
