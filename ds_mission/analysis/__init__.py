"""Offline analysis of flights: evaluation suites, statistics, figures, reports, optimal control."""
