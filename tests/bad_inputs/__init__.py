"""Invalid inputs that must be rejected with one line (docs/bad-inputs.md) and the scripts that write them."""
