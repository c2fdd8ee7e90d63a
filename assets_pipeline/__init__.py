"""assets_pipeline."""
