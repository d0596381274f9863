"""taskpose.evaluation."""
