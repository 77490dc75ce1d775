"""A nuScenes dataroot made of the real keyframe in tests/data/nuscenes_sample, with a ``nuinsseg.json`` in the
nuInsSeg devkit's exact layout (``scenes.nuinsseg`` describes it).

Invented here, because sample.json carries none of them: every token (``NuScenesWriter``'s deterministic
ones), the file names (nuScenes-style), and each box's nuScenes category (sample.json has detection classes
only; each box gets the categories of its class in turn). One extra annotation, an animal (no detection
class), stands 8 m ahead of the ego.

The 3D-box <-> camera-box link assumed: a devkit 2D box of a camera belongs to the 3D box of its class whose
projected centre and camera depth are nearest (pixel distance + |depth difference| in metres), the match of
tests/scenes/test_realdata_projection.py. The builder checks that this link is one-to-one in every camera.

Masks: each linked devkit box snapped outward to whole pixels, the pixel squares [X1, X2) x [Y1, Y2) with
X1 = floor(x_min), X2 = ceil(x_max) (and Y alike); pycocotools rasterises a polygon with these integer
corners to exactly these pixels (COCO's pixel (r, c) is the square [c, c + 1) x [r, r + 1)). The linked
boxes take the devkit's mask forms in turn:

0. one polygon;
1. one RLE dict (the form nuinsseg_converter.py reads);
2. two polygons (the top and bottom halves) with an empty polygon between them;
3. a list of two RLE dicts (the left and right halves).

Extra records, each expected to be skipped: the converter's empty-mask sentinel and a mask that is one
empty polygon (each for a box in a camera that has no devkit box of it), an unknown annotation token, and
the animal (a category outside the ten classes).
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from scenes.classes import CATEGORY_TO_DETECTION, DETECTION_CLASSES
from scenes.geometry import matrix_to_quaternion, project_points, rotz
from scenes.masks import encode_mask
from scenes.nuinsseg import EMPTY_RLE_COUNTS, NUINSSEG_FILE
from scenes.sample_json import CameraBox, load_sample_json
from scenes.schema import CAMERAS, LIDAR
from scenes.structures import Sample
from scenes.writer import NuScenesWriter, make_token

VERSION = "v1.0-nuinsseg-fixture"
LOG = "n015-2018-07-24-11-22-45+0800"
ANIMAL = "animal"
UNKNOWN_TOKEN = make_token("nuinsseg-fixture", "no such annotation")


@dataclass(frozen=True)
class Rect:
    """Whole-pixel rectangle: columns x1 .. x2 - 1, rows y1 .. y2 - 1."""

    x1: int
    y1: int
    x2: int
    y2: int

    @classmethod
    def around(cls, bbox_xyxy) -> "Rect":
        x1, y1, x2, y2 = bbox_xyxy
        r = cls(int(np.floor(x1)), int(np.floor(y1)), int(np.ceil(x2)), int(np.ceil(y2)))
        assert r.x2 > r.x1 and r.y2 > r.y1, f"degenerate devkit box {bbox_xyxy}"
        return r

    def polygon(self) -> list[float]:
        return [float(v) for v in (self.x1, self.y1, self.x2, self.y1, self.x2, self.y2, self.x1, self.y2)]

    def pixels(self, height: int, width: int) -> np.ndarray:
        m = np.zeros((height, width), bool)
        m[self.y1:self.y2, self.x1:self.x2] = True
        return m

    def split(self, vertical: bool) -> tuple["Rect", "Rect"]:
        """Two halves: top/bottom (vertical) or left/right."""
        if vertical:
            ym = (self.y1 + self.y2) // 2
            return Rect(self.x1, self.y1, self.x2, ym), Rect(self.x1, ym, self.x2, self.y2)
        xm = (self.x1 + self.x2) // 2
        return Rect(self.x1, self.y1, xm, self.y2), Rect(xm, self.y1, self.x2, self.y2)


@dataclass(frozen=True)
class ExpectedMask:
    """A mask the conversion must write."""

    camera: str
    sample_data_token: str
    ann_token: str
    instance_token: str
    label: int
    rect: Rect


@dataclass(frozen=True)
class NuInsSegKeyframe:
    root: Path
    version: str
    sample_token: str
    cam_tokens: dict[str, str]
    records: list[dict]
    expected: list[ExpectedMask]
    empty: int                    # records whose mask has no pixels
    non_detection: dict[str, int]
    unknown_tokens: list[str]

    @property
    def source(self) -> Path:
        return self.root / self.version / NUINSSEG_FILE


def link_camera_boxes(sample: Sample, cam_boxes: dict[str, list[CameraBox]]) -> list[tuple[str, int, CameraBox]]:
    """(camera, 3D box index, devkit box) for every devkit box, by the link in the module docstring."""
    links = []
    for name in CAMERAS:
        cam = sample.cameras[name]
        uv, depth, _ = project_points(sample.boxes.centers, sample.lidar2img(name), cam.width, cam.height)
        chosen = []
        for cb in cam_boxes[name]:
            cand = np.flatnonzero(sample.boxes.labels == cb.label)
            cost = np.linalg.norm(uv[cand] - cb.center_2d, axis=1) + np.abs(depth[cand] - cb.depth)
            chosen.append(int(cand[np.argmin(cost)]))
            links.append((name, chosen[-1], cb))
        assert len(set(chosen)) == len(chosen), f"{name}: two devkit boxes link to one 3D box"
    return links


def invented_categories(labels: np.ndarray) -> list[str]:
    """Each box's nuScenes category: the categories of its detection class, in turn."""
    per_class = {c: sorted(k for k, v in CATEGORY_TO_DETECTION.items() if v == c) for c in DETECTION_CLASSES}
    seen = {c: 0 for c in DETECTION_CLASSES}
    out = []
    for label in labels:
        c = DETECTION_CLASSES[int(label)]
        out.append(per_class[c][seen[c] % len(per_class[c])])
        seen[c] += 1
    return out


def _pose(matrix: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return matrix[:3, 3], matrix_to_quaternion(matrix[:3, :3])


def _write_tables(real_dir: Path, root: Path, sample: Sample, categories: list[str]):
    """The keyframe as nuScenes tables; returns (writer, sample token, annotation tokens, instance tokens)."""
    w = NuScenesWriter(root, VERSION)
    lidar_cs = w.add_calibrated_sensor(w.add_sensor(LIDAR, "lidar"), *_pose(sample.lidar2ego))
    log = w.add_log(LOG, "n015", "2018-07-24", "singapore-onenorth")
    w.add_map("maps/fixture.png", [log])
    scene = w.add_scene("scene-0061", log, "the real keyframe of tests/data/nuscenes_sample")
    tok = w.add_sample(scene, sample.timestamp)
    lidar_file = f"samples/{LIDAR}/{LOG}__{LIDAR}__{sample.timestamp}.pcd.bin"
    w.write_file(lidar_file, (real_dir / "LIDAR_TOP.pcd.bin").read_bytes())
    w.add_sample_data(tok, w.add_ego_pose(sample.timestamp, *_pose(sample.ego2global), key=LIDAR), lidar_cs,
                      sample.timestamp, lidar_file, is_key_frame=True)
    for name in CAMERAS:
        cam = sample.cameras[name]
        cs = w.add_calibrated_sensor(w.add_sensor(name, "camera"), *_pose(cam.sensor2ego), cam.intrinsic)
        fname = f"samples/{name}/{LOG}__{name}__{cam.timestamp}.jpg"
        w.write_file(fname, Path(cam.path).read_bytes())
        w.add_sample_data(tok, w.add_ego_pose(cam.timestamp, *_pose(cam.ego2global), key=name), cs, cam.timestamp,
                          fname, is_key_frame=True, width=cam.width, height=cam.height)
    lidar2global = sample.ego2global @ sample.lidar2ego
    b = sample.boxes
    centers = np.vstack([b.centers, [[0.0, 8.0, -1.2]]])
    sizes = np.vstack([b.sizes, [[0.5, 1.0, 0.8]]])
    yaws = np.append(b.yaws, np.pi / 2)
    npts = np.append(b.num_lidar_pts, 12)
    anns, insts = [], []
    for j, category in enumerate(categories + [ANIMAL]):
        inst = w.add_instance(category, f"box-{j}")
        q = matrix_to_quaternion(lidar2global[:3, :3] @ rotz(yaws[j]))
        anns.append(w.add_sample_annotation(tok, inst, lidar2global[:3, :3] @ centers[j] + lidar2global[:3, 3],
                                            sizes[j], q, num_lidar_pts=int(npts[j])))
        insts.append(inst)
    w.write()
    return w, tok, anns, insts


def _mask_form(form: int, rect: Rect, height: int, width: int):
    """The ``instance_mask`` of a linked box in the given form (module docstring)."""
    if form == 0:
        return [rect.polygon()]
    if form == 1:
        return encode_mask(rect.pixels(height, width))
    if form == 2:
        top, bottom = rect.split(vertical=True)
        return [top.polygon(), [], bottom.polygon()]
    left, right = rect.split(vertical=False)
    return [encode_mask(left.pixels(height, width)), encode_mask(right.pixels(height, width))]


def _record(ann: str, inst: str, sd: str, filename: str, category: str, bbox, npts: int, mask) -> dict:
    """A record with the fields the nuInsSeg export writes (export_2d_annotations_as_json.py)."""
    return {"attribute_tokens": [], "bbox_corners": [float(v) for v in bbox], "category_name": category,
            "filename": filename, "instance_mask": mask, "instance_token": inst, "next": "", "prev": "",
            "num_lidar_pts": int(npts), "num_radar_pts": 0, "sample_data_token": sd, "token": ann,
            "visibility_token": "4"}


def _unlinked_pairs(links) -> list[tuple[str, int]]:
    """(camera, box) pairs of linked boxes in cameras that have no devkit box of them."""
    linked = {(c, j) for c, j, _ in links}
    return [(c, j) for j in sorted({j for _, j, _ in links}) for c in CAMERAS if (c, j) not in linked]


def write_nuinsseg_keyframe(real_dir: str | Path, root: str | Path) -> NuInsSegKeyframe:
    """Write the dataroot and its nuinsseg.json under ``root``; returns what the conversion must give."""
    real_dir, root = Path(real_dir), Path(root)
    sample, cam_boxes = load_sample_json(real_dir)
    categories = invented_categories(sample.boxes.labels)
    w, tok, anns, insts = _write_tables(real_dir, root, sample, categories)
    sd = {r["token"]: r for r in w.tables["sample_data"]}
    cam_sd = {c: next(t for t, r in sd.items() if r["filename"].startswith(f"samples/{c}/")) for c in CAMERAS}
    links = link_camera_boxes(sample, cam_boxes)
    records, expected = [], []
    for k, (name, j, cb) in enumerate(links):
        cam, rect = sample.cameras[name], Rect.around(cb.bbox_xyxy)
        records.append(_record(anns[j], insts[j], cam_sd[name], sd[cam_sd[name]]["filename"], categories[j],
                               cb.bbox_xyxy, sample.boxes.num_lidar_pts[j], _mask_form(k % 4, rect, cam.height,
                                                                                      cam.width)))
        expected.append(ExpectedMask(name, cam_sd[name], anns[j], insts[j], int(cb.label), rect))
    (c0, j0), (c1, j1) = _unlinked_pairs(links)[:2]
    front = cam_sd["CAM_FRONT"]
    some = Rect(760, 480, 840, 560)
    extras = [
        (anns[j0], insts[j0], cam_sd[c0], categories[j0], {"size": [900, 1600], "counts": EMPTY_RLE_COUNTS}),
        (anns[j1], insts[j1], cam_sd[c1], categories[j1], [[]]),
        (UNKNOWN_TOKEN, insts[0], front, categories[0], [some.polygon()]),
        (anns[-1], insts[-1], front, ANIMAL, [some.polygon()]),
    ]
    for ann, inst, cam_token, category, mask in extras:
        records.append(_record(ann, inst, cam_token, sd[cam_token]["filename"], category,
                               [some.x1, some.y1, some.x2, some.y2], 1, mask))
    path = root / VERSION / NUINSSEG_FILE
    path.write_text(json.dumps(records, sort_keys=True, indent=4))   # as the nuInsSeg export writes it
    return NuInsSegKeyframe(root, VERSION, tok, cam_sd, records, expected, empty=2, non_detection={ANIMAL: 1},
                            unknown_tokens=[UNKNOWN_TOKEN])
