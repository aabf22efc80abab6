"""Benchmarks around the library: perturbations, generated sets, batch runs, reports."""
