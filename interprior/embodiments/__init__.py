"""embodiments."""
