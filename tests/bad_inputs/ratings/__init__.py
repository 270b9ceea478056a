"""Bad ratings CSVs for `phri analyze --ratings` (make_ratings.py writes them)."""
