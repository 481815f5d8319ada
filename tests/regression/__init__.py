"""Regression tests on tracking-loss rates against tests/golden/ (see README)."""
