"""Runs, metrics, tolerance budgets, the command line and parallel execution."""
