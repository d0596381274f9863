"""taskpose.estimators."""
