"""Helpers shared by tests/, sitl_tests/ and benchmarks/ (never imported by the product)."""
