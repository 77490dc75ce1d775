"""experiment: the recipe that composes scenes, seg2d, painting and det3d into the per-class report."""
