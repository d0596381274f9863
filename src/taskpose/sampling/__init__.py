"""taskpose.sampling."""
