"""Harnesses that attack the product from outside: the fault matrix (``harness.faults``) and the crash harness
(``harness.crash``). Part of the checkout, not of the installed package; ``phri bench faults|crash`` run them."""
