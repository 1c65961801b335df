"""Training entry points, one module per stage; checkpoints carry their config."""
