"""The evaluation manifest: deterministic, versioned, content-hashed, refused when stale."""

from __future__ import annotations

import json

import pytest

from conftest import box_scene
from pipeline_fixtures import write_long_dataset
from scemos_jax.errors import DataError, ScemosError
from scemos_jax.evaluate.cases import stratum
from scemos_jax.evaluate.manifest import VERSION, _selection, build_manifest, content_hash, manifest_for, read_manifest


@pytest.fixture(scope="session")
def long_data(tmp_path_factory):
    return write_long_dataset(tmp_path_factory.mktemp("manifest") / "data")


def test_manifest_cases_come_from_the_test_split(long_data):
    m = build_manifest(long_data, 10.0, max_cases=8, max_frames=80, min_frames=16, seed=3)
    assert m["version"] == VERSION and m["split"] == "test"
    [case] = m["cases"]  # room_c holds one test sequence with one annotation
    assert case["scene"] == "room_c" and case["sequence"] == "c_walk" and case["instructions"] == ["walk away from the sofa"]
    assert case["frames"] == 80 and case["frames"] % 4 == 0  # 200 frames at 20 fps = 100 at 10 fps, capped
    assert case["start"] == pytest.approx([4.5, 3.5], abs=0.02) and case["seed"] == 3
    assert set(case) == {"id", "scene", "sequence", "annotation", "start", "yaw", "instructions", "frames",
                         "capture", "target", "action", "seed", "stratum", "start_distance"}
    assert case["stratum"] == "in place" and case["start_distance"] is None  # no target
    assert m["counts"] == {"test": 1, "target": 0, "kept": 1, "target_kept": 0}


def test_a_validation_manifest_holds_only_the_validation_rooms(long_data):
    test = build_manifest(long_data, 10.0, 8, 80, 16, 0)
    val = build_manifest(long_data, 10.0, 8, 80, 16, 0, split="val")
    assert val["split"] == "val" and {c["scene"] for c in val["cases"]} == {"room_b"}
    assert "val" in val["counts"] and val["hash"] != test["hash"]
    with pytest.raises(DataError, match="no nope split"):
        build_manifest(long_data, 10.0, 8, 80, 16, 0, split="nope")


def test_manifest_is_deterministic_and_hashed(long_data, tmp_path):
    a = build_manifest(long_data, 10.0, 8, 80, 16, 0)
    b = build_manifest(long_data, 10.0, 8, 80, 16, 0)
    assert json.dumps(a, sort_keys=True) == json.dumps(b, sort_keys=True)
    assert a["hash"] == content_hash(a)
    assert build_manifest(long_data, 10.0, 8, 40, 16, 0)["hash"] != a["hash"]
    path = tmp_path / "manifest.json"
    first = manifest_for(path, long_data, 10.0, 8, 80, 16, 0)
    assert manifest_for(path, long_data, 10.0, 8, 80, 16, 0) == first  # read back, not rebuilt
    with pytest.raises(ScemosError, match="other evaluate settings"):
        manifest_for(path, long_data, 10.0, 4, 80, 16, 0)


def test_tampered_or_newer_manifest_is_refused(long_data, tmp_path):
    path = tmp_path / "manifest.json"
    m = manifest_for(path, long_data, 10.0, 8, 80, 16, 0)
    edited = dict(m, cases=[dict(m["cases"][0], frames=40)])
    path.write_text(json.dumps(edited))
    with pytest.raises(DataError, match="does not match its hash"):
        read_manifest(path)
    newer = dict(m, version=VERSION + 1)
    path.write_text(json.dumps(newer))
    with pytest.raises(DataError, match="version"):
        read_manifest(path)


def test_too_short_cases_are_left_out(long_data):
    with pytest.raises(DataError, match="no test annotation"):
        build_manifest(long_data, 10.0, 8, 80, min_frames=120, seed=0)


class _Scene:
    def __init__(self):
        self.objects = {o.instance_id: o for o in box_scene()[1]}

    def object(self, instance_id):
        return self.objects[instance_id]


def test_strata_by_the_distance_from_the_start_to_the_target_area():
    scene = _Scene()  # the sofa's seat: x 0.6-2.4, z 3.05-3.55
    def case(action, start, target=0):
        return {"action": action, "start": start, "target": target}
    assert stratum(scene, case("sit", [1.5, 1.0])) == ("navigation", pytest.approx(2.05))
    assert stratum(scene, case("sit", [1.5, 2.5])) == ("at target", pytest.approx(0.55))
    assert stratum(scene, case("sit", [1.5, 3.3])) == ("at target", 0.0)
    assert stratum(scene, case("stand_up", [1.5, 3.3]))[0] == "in place"  # starts on the seat
    assert stratum(scene, case("step_down", [0.8, 0.7], target=2))[0] == "in place"
    assert stratum(scene, case("walk", [4.5, 0.5], target=None)) == ("in place", None)
    # a walk to the table (no affordance): its bounding-box footprint x 3.2-4.2, z 1.5-2.3
    assert stratum(scene, case("walk", [0.5, 1.9], target=1)) == ("navigation", pytest.approx(2.7))


def test_selection_keeps_every_target_case_first():
    cases = list(range(10))
    targets = [1, 4, 7]
    assert _selection(cases, targets, 20, 0) == list(range(10))  # all fit
    kept = _selection(cases, targets, 5, 0)
    assert len(kept) == 5 and set(targets) <= set(kept) and kept == sorted(kept)
    assert _selection(cases, targets, 5, 0) == kept  # seeded
    only = _selection(cases, targets, 2, 0)
    assert len(only) == 2 and set(only) <= set(targets)  # too many targets: a subset of them alone
