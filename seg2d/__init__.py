"""seg2d."""
