"""The test suite: unit/, integration/ and harness/ (the rule is in tests/conftest.py and docs/architecture.md)."""
