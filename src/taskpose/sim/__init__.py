"""taskpose.sim."""
