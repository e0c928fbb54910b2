"""Benchmarks behind `sesc bench ...`: each module measures one thing and prints figures (not tests)."""
