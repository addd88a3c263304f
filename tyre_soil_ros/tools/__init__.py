"""Offline tools behind the tyre-soil command line (figures, tuning)."""
