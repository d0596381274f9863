"""taskpose.parts."""
