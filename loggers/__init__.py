"""Capture and files: MCAP writing and reading, recovery, export, lab-export import and UDP capture."""
