"""Harness tests: the product under injected faults, through the top-level `harness` package."""
