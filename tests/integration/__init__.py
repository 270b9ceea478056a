"""Integration tests: the `phri` command line (in process or as a child) and real child processes."""
