# Painting defaults (painting.config.PaintConfig). docs/PAINTING.md gives the measured effect of each choice.
policy: max_foreground      # max_foreground | mean | elementwise_max
min_depth: 1.0              # near plane (m); nearer points are not painted by that camera
occlusion:
  enabled: false            # per-camera z-buffer filter (off = classic PointPainting); the experiment measures both
  cell_deg: 0.25            # z-buffer cell size in degrees (pixels = radians * focal length)
  window_x: 1               # min-filter half-width in cells
  window_y: 2               # min-filter half-height in cells (LiDAR rings are sparser vertically)
  rel_tol: 0.25             # occluded if depth > d_min * (1 + rel_tol) + abs_tol
  abs_tol: 0.5
