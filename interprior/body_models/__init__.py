"""body_models."""
