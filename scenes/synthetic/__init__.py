"""The synthetic world: a generated driving dataset written in the real nuScenes schema.

Only this subpackage imports open3d (raycasting of the LiDAR and the cameras). Entry points:
``scenes.synthetic.config.load_world_config`` and ``scenes.synthetic.job.generate_dataset``; the design is
documented in docs/SYNTHETIC_WORLD.md.
"""
from scenes.synthetic.config import WorldConfig, load_world_config

VERSION = "v1.0-synthetic"
TRAIN_SPLIT = "synthetic_train"
VAL_SPLIT = "synthetic_val"

__all__ = ["WorldConfig", "load_world_config", "VERSION", "TRAIN_SPLIT", "VAL_SPLIT"]
