"""scenes: the sensor data layer (nuScenes schema) shared by seg2d, painting and det3d. numpy only."""
from scenes.classes import CLASS_TO_ID, DETECTION_CLASSES, NUM_CLASSES, category_to_detection_name
from scenes.layout import SCORE_CHANNELS
from scenes.errors import DataError, UnknownTokenError
from scenes.reader import NuScenesReader
from scenes.schema import CAMERAS, LIDAR
from scenes.structures import Boxes3D, CameraFrame, Sample
from scenes.writer import NuScenesWriter

__all__ = [
    "Boxes3D", "CameraFrame", "Sample", "NuScenesReader", "NuScenesWriter", "DataError", "UnknownTokenError",
    "DETECTION_CLASSES", "CLASS_TO_ID", "NUM_CLASSES", "SCORE_CHANNELS", "CAMERAS", "LIDAR",
    "category_to_detection_name",
]
