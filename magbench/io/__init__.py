"""Inputs: the scenario schema, recorded-data files and third-party recordings."""
