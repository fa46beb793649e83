import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from softregen import morphology
from softregen.morphology import MorphologyError

from conftest import reference_robots

bodies = arrays(np.uint8, st.tuples(st.integers(1, 5), st.integers(1, 6), st.integers(1, 6)),
                elements=st.integers(0, 4))


@pytest.mark.parametrize("bad, match", [
    (np.zeros((7, 7), np.uint8), "3-D"),
    (np.zeros((1, 0, 7), np.uint8), "empty axis"),
    (np.zeros((2, 2, 2), np.float32), "integer"),
    (np.zeros((2, 2, 2), bool), "integer"),
    (np.full((2, 2, 2), 7, np.int64), r"unknown cell type ids \[7\]"),
    (np.full((2, 2, 2), -1, np.int64), r"unknown cell type ids \[-1\]"),
])
def test_validate_rejects_bad_bodies_with_a_clear_message(bad, match):
    with pytest.raises(MorphologyError, match=match):
        morphology.validate(bad)


def test_validate_returns_uint8_without_changing_values():
    m = np.arange(24).reshape(2, 3, 4) % 5
    out = morphology.validate(m.astype(np.int64))
    assert out.dtype == np.uint8 and np.array_equal(out, m)


def test_components_are_face_connected(l_shape):
    labels, n = morphology.components(l_shape)
    assert n == 1
    diag = np.zeros((2, 2, 2), np.uint8)
    diag[0, 0, 0] = diag[1, 1, 1] = 1  # touch only at a corner: two pieces
    assert morphology.components(diag)[1] == 2
    edge = np.zeros((1, 2, 2), np.uint8)
    edge[0, 0, 0] = edge[0, 1, 1] = 2  # touch only at an edge: two pieces
    assert morphology.components(edge)[1] == 2
    assert morphology.components(np.zeros((2, 2, 2), np.uint8))[1] == 0


def test_largest_component_keeps_the_biggest_piece():
    m = np.zeros((1, 5, 5), np.uint8)
    m[0, 0, :3] = 1
    m[0, 4, 4] = 3
    kept = morphology.largest_component(m)
    assert morphology.num_voxels(kept) == 3 and kept[0, 4, 4] == 0


@given(bodies)
@settings(max_examples=60, deadline=None)
def test_counts_sum_to_grid_size_and_pieces_partition_the_voxels(m):
    c = morphology.counts(m)
    assert sum(c.values()) == m.size
    assert m.size - c["empty"] == morphology.num_voxels(m)
    labels, n = morphology.components(m)
    assert np.array_equal(labels > 0, m > 0)
    assert set(np.unique(labels[labels > 0]).tolist()) == set(range(1, n + 1))


@given(bodies)
@settings(max_examples=60, deadline=None)
def test_layers_round_trip(m):
    assert np.array_equal(morphology.from_layers(morphology.to_layers(m), m.shape), m)


@given(bodies)
@settings(max_examples=25, deadline=None)
def test_vxa_round_trip(tmp_path_factory, m):
    path = tmp_path_factory.mktemp("vxa") / "robot.vxa"
    morphology.write_vxa(m, path)
    assert np.array_equal(morphology.read_vxa(path), m)


def test_npy_round_trip(tmp_path, l_shape):
    path = morphology.save(l_shape, tmp_path / "robot.npy")
    assert np.array_equal(morphology.load(path), l_shape)


def test_reference_layers_match_voxelyze_encoding():
    for robot in reference_robots("3d")[:5] + reference_robots("2d")[:5]:
        m = morphology.from_layers(robot["layers"], robot["shape_zyx"])
        assert morphology.num_voxels(m) == robot["voxels"]
        assert morphology.to_layers(m) == robot["layers"]


def test_read_vxa_accepts_base64_zlib_layers(tmp_path, l_shape):
    import base64
    import zlib

    text = morphology.vxa_text(l_shape)
    for s in morphology.to_layers(l_shape):
        raw = (np.frombuffer(s.encode(), np.uint8) - ord("0")).astype(np.uint8).tobytes()
        text = text.replace(f"<![CDATA[{s}]]>", base64.b64encode(zlib.compress(raw)).decode(), 1)
    text = text.replace('Compression="ASCII_READABLE"', 'Compression="ZLIB"')
    path = tmp_path / "voxcad.vxa"
    path.write_text(text)
    assert np.array_equal(morphology.read_vxa(path), l_shape)


def test_vxa_written_with_paper_materials(tmp_path, l_shape):
    import xml.etree.ElementTree as ET

    root = ET.parse(morphology.write_vxa(l_shape, tmp_path / "r.vxa")).getroot()
    mats = {int(m.get("ID")): m for m in root.iter("Material")}
    assert sorted(mats) == [1, 2, 3, 4]
    assert float(mats[2].findtext("Mechanical/Elastic_Mod")) == 5e7
    assert float(mats[4].findtext("Mechanical/CTE")) == -0.01


@pytest.mark.parametrize("mutate, match", [
    (lambda t: t.replace("<Z_Voxels>3</Z_Voxels>", "<Z_Voxels>4</Z_Voxels>"), "Z_Voxels is 4"),
    (lambda t: t.replace("<![CDATA[12341", "<![CDATA[1234"), "layer 0"),
    (lambda t: t.replace("<![CDATA[12341", "<![CDATA[12391"), "unknown cell type ids \\[9\\]"),
    (lambda t: t.replace("</VXA>", ""), "truncated or damaged VXA"),
    (lambda t: t.split("<Structure")[0] + "</VXC></VXA>", "no <Structure>"),
])
def test_corrupt_vxa_is_rejected(tmp_path, l_shape, mutate, match):
    path = tmp_path / "bad.vxa"
    path.write_text(mutate(morphology.vxa_text(l_shape)))
    with pytest.raises(MorphologyError, match=match):
        morphology.read_vxa(path)


def test_load_rejects_missing_and_unknown_files(tmp_path):
    with pytest.raises(MorphologyError, match="no such file"):
        morphology.load(tmp_path / "nope.vxa")
    with pytest.raises(MorphologyError, match="unknown robot file type"):
        morphology.load(tmp_path / "robot.stl")
    np.save(tmp_path / "f.npy", np.ones((2, 2, 2), np.float64))
    with pytest.raises(MorphologyError, match="integer"):
        morphology.load(tmp_path / "f.npy")


def test_load_reference_robot_by_id():
    from conftest import REFERENCE

    robot = reference_robots("3d")[3]
    m = morphology.load(f"{REFERENCE / 'voxelyze_3d_calibration.json'}#{robot['id']}")
    assert morphology.to_layers(m) == robot["layers"]
    with pytest.raises(MorphologyError, match="no robot with id"):
        morphology.load(f"{REFERENCE / 'voxelyze_3d_calibration.json'}#nobody")
