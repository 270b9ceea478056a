"""Unit tests: one process, Python APIs only (no child process, no `phri` command line, no harness)."""
