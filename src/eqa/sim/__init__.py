"""The simulator: renderer, agent motion, Gymnasium environment, maps."""
