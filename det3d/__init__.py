"""det3d."""
