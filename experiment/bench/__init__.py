"""Benchmarks that measure the product (phri bench controller | loop | rate | analysis); the harnesses that
attack it (faults, crash) are the checkout's top-level harness/ package."""

from experiment.exports import lazy

__all__, __getattr__ = lazy(
    __name__,
    """
    cmd_bench: BENCHES
""",
)
