"""taskpose.success."""
