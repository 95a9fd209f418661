"""Offline re-runs of identification and design against recordings (comes with the replay issue)."""
