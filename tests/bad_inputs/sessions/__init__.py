"""Corrupted session trees built at test time (make_sessions.py)."""
