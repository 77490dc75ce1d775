"""Results JSON: lossless round trip, devkit-readable, and errors that name the file and the field."""

from __future__ import annotations

import json

import numpy as np
import pytest
from nuscenes.eval.common.loaders import load_prediction
from nuscenes.eval.detection.data_classes import DetectionBox

from _eval_cases import random_case
from det3d.eval.boxes import DetectionBoxes
from det3d.eval.results_json import ResultsFormatError, make_meta, read_results, results_to_dict, write_results


def _preds() -> DetectionBoxes:
    rng = np.random.default_rng(11)
    _, pred, _, _ = random_case(rng)
    while not any(pred.values()):
        _, pred, _, _ = random_case(rng)
    boxes = DetectionBoxes.from_devkit(pred)
    return DetectionBoxes(boxes.sample_tokens, boxes.sample_idx, boxes.translation, boxes.size, boxes.rotation,
                          boxes.velocity, boxes.label, boxes.score, boxes.attribute, np.full(len(boxes), -1))


def test_round_trip_is_lossless_and_keeps_order(tmp_path):
    preds = _preds()
    vel = preds.velocity.copy()
    vel[0] = np.nan  # an unknown velocity survives as NaN
    preds = DetectionBoxes(preds.sample_tokens, preds.sample_idx, preds.translation, preds.size, preds.rotation,
                           vel, preds.label, preds.score, preds.attribute, preds.num_pts)
    path = tmp_path / "results.json"
    meta = make_meta(use_camera=True)
    write_results(path, preds, meta)
    back, meta_back = read_results(path, sample_tokens=preds.sample_tokens)
    assert meta_back == meta and back.sample_tokens == preds.sample_tokens
    for f in ("sample_idx", "translation", "size", "rotation", "label", "score", "attribute", "num_pts"):
        np.testing.assert_array_equal(getattr(back, f), getattr(preds, f), err_msg=f)
    np.testing.assert_array_equal(back.velocity, preds.velocity)  # nan == nan here
    assert not list(tmp_path.glob("*.tmp"))


def test_devkit_reads_our_file_identically(tmp_path):
    preds = _preds()
    path = tmp_path / "results.json"
    write_results(path, preds, make_meta())
    dk, meta = load_prediction(str(path), 500, DetectionBox)
    assert meta == make_meta()
    assert [b.sample_token for b in dk.all] == [preds.sample_tokens[i] for i in preds.sample_idx]
    np.testing.assert_array_equal(np.array([b.translation for b in dk.all]), preds.translation)
    np.testing.assert_array_equal(np.array([b.detection_score for b in dk.all]), preds.score)
    assert [b.detection_name for b in dk.all] == preds.detection_names


def _valid() -> dict:
    box = {"sample_token": "a", "translation": [1.0, 2.0, 3.0], "size": [1.0, 2.0, 1.5],
           "rotation": [1.0, 0.0, 0.0, 0.0], "velocity": [0.0, 0.0], "detection_name": "car",
           "detection_score": 0.5, "attribute_name": "vehicle.parked"}
    return {"meta": make_meta(), "results": {"a": [box, {**box, "detection_score": 0.25}],
                                             "b": [{**box, "sample_token": "b"}]}}


def _write(tmp_path, content) -> str:
    path = tmp_path / "bad_results.json"
    path.write_text(json.dumps(content))
    return str(path)


def _broken(mutate):
    content = _valid()
    mutate(content)
    return content


BAD = [
    ("missing sample", lambda c: c["results"].pop("b"), r"results: sample 'b' of the evaluation split is missing"),
    ("too many boxes", lambda c: c["results"].__setitem__("a", c["results"]["a"] * 251),
     r"results\['a'\]: 502 boxes; at most 500"),
    ("unknown class", lambda c: c["results"]["a"][1].__setitem__("detection_name", "tram"),
     r"results\['a'\]\[1\]\.detection_name: unknown class 'tram'"),
    ("nan score", lambda c: c["results"]["b"][0].__setitem__("detection_score", float("nan")),
     r"results\['b'\]\[0\]\.detection_score: must be a finite number, got nan"),
    ("quaternion length", lambda c: c["results"]["a"][0].__setitem__("rotation", [1.0, 0.0, 0.0]),
     r"results\['a'\]\[0\]\.rotation: must be a list of 4 numbers"),
    ("unknown attribute", lambda c: c["results"]["a"][0].__setitem__("attribute_name", "vehicle.flying"),
     r"results\['a'\]\[0\]\.attribute_name: unknown attribute"),
    ("missing field", lambda c: c["results"]["a"][1].pop("velocity"), r"results\['a'\]\[1\]\.velocity: missing"),
    ("token mismatch", lambda c: c["results"]["a"][0].__setitem__("sample_token", "b"),
     r"results\['a'\]\[0\]\.sample_token: 'b' differs"),
    ("zero size", lambda c: c["results"]["b"][0].__setitem__("size", [1.0, 0.0, 1.0]),
     r"results\['b'\]\[0\]\.size: must be > 0"),
    ("string coordinate", lambda c: c["results"]["a"][1].__setitem__("translation", [1.0, "2", 3.0]),
     r"results\['a'\]\[1\]\.translation: must contain only numbers"),
    ("no meta", lambda c: c.pop("meta"), r": meta: missing"),
    ("meta flag", lambda c: c["meta"].__setitem__("use_lidar", "yes"), r"meta\.use_lidar: must be true or false"),
    ("extra sample", lambda c: c["results"].__setitem__("zz", []), r"results: sample 'zz' is not in the evaluation split"),
]


@pytest.mark.parametrize("what,mutate,message", BAD, ids=[b[0] for b in BAD])
def test_bad_input_names_file_and_field(tmp_path, what, mutate, message):
    path = _write(tmp_path, _broken(mutate))
    with pytest.raises(ResultsFormatError, match=message) as err:
        read_results(path, sample_tokens=["a", "b"])
    assert str(err.value).startswith(path + ": ")


def test_valid_file_reads(tmp_path):
    preds, meta = read_results(_write(tmp_path, _valid()), sample_tokens=["b", "a"])
    assert preds.sample_tokens == ("b", "a")
    assert preds.sample_idx.tolist() == [1, 1, 0]  # rows in file order, indices in split order
    assert preds.score.tolist() == [0.5, 0.25, 0.5]
    assert results_to_dict(preds, meta)["results"]["a"][1]["detection_score"] == 0.25


def test_not_json_names_file(tmp_path):
    path = tmp_path / "broken.json"
    path.write_text("{not json")
    with pytest.raises(ResultsFormatError, match="broken.json: not valid JSON"):
        read_results(path)
