"""seg2d: the LWSIS weak instance segmenter (CondInst + BoxInst losses + LiDAR PLA / GCR supervision).

This ``__init__`` imports nothing, so torch-free callers (painting) can import
:mod:`seg2d.score_source` without pulling in torch. Entry points:

- :func:`seg2d.config_io.load_config` / :class:`seg2d.config.Seg2DConfig`: the configuration;
- :func:`seg2d.model.build_model`: the model; its ``forward`` returns the training losses;
- :func:`seg2d.pla.pla_labels`: LiDAR label generation for one camera image (numpy, data-loader side);
- :class:`seg2d.inference.SegmenterScoreSource`: images -> per-pixel class score maps for painting.
"""
