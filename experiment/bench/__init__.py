"""Benchmarks that measure the product (phri bench controller | loop | rate | analysis); the harnesses that
attack it (faults, crash) are the checkout's top-level harness/ package."""

from experiment.exports import lazy

_EXPORTS = {
    "BENCHES": "experiment.bench.cmd_bench",
}
__all__ = list(_EXPORTS)
__getattr__ = lazy(__name__, _EXPORTS)
