"""Scoring: the metric registry, metrics, Cramer-Rao bounds, error budgets and statistics."""
