"""General numerical solvers used by estimators (the moment-form Newton)."""
