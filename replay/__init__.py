"""Offline re-runs against recordings: identification and its comparison, convergence bounds, redesign, sweeps."""
