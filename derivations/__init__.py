"""One module per exam problem: the reasoning, computed from the models."""
