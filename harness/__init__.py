"""Harnesses that attack the product from outside, part of the checkout and not of the installed package: the fault
matrix (harness.faults) and the crash harness (harness.crash), run by ``phri bench faults|crash``."""

from harness.crash import HarnessConfig, run_harness
from harness.faults import format_matrix, run_matrix

__all__ = ["HarnessConfig", "format_matrix", "run_harness", "run_matrix"]
