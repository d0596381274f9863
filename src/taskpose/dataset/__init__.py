"""taskpose.dataset."""
