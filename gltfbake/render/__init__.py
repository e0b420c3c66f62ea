"""Pictures on the CPU: the rasteriser and previews."""
