"""Exporters without Blender: PNG/EXR textures, OBJ+MTL, PLY with colours, the deliverable layout,
each read back with an independent reader (OpenCV, OpenEXR, trimesh, plyfile)."""
from __future__ import annotations

import json

import numpy as np
import pytest

from blender_addon.export.deliverable import FOLDERS, open_deliverable, vertex_colours, write_json, write_textured_model
from blender_addon.export.images import encode_png, write_exr, write_png, write_texture
from blender_addon.export.transform import ExportTransform
from blender_addon.errors import TexturingError
from blender_addon.texturing.image import srgb_to_uint8

from .fixtures.texture_scene import face_bake, face_mesh


@pytest.mark.parametrize("shape,dtype", [((17, 23), np.uint8), ((17, 23, 3), np.uint8), ((5, 7, 4), np.uint8),
                                         ((9, 11, 3), np.uint16), ((9, 11), np.uint16), ((1, 1, 4), np.uint8)])
def test_png_reads_back_with_opencv(tmp_path, shape, dtype):
    import cv2

    rng = np.random.default_rng(0)
    pixels = rng.integers(0, np.iinfo(dtype).max + 1, size=shape, dtype=dtype)
    path = write_png(tmp_path / "x.png", pixels)
    back = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if back.ndim == 3 and back.shape[2] >= 3:
        back = np.concatenate([back[..., 2::-1], back[..., 3:]], axis=2)  # BGR(A) -> RGB(A)
    assert back.dtype == dtype and np.array_equal(back.reshape(shape), pixels)
    assert not list(tmp_path.glob(".tmp-*"))


def test_png_and_texture_errors(tmp_path):
    with pytest.raises(TexturingError, match="uint8 or uint16"):
        encode_png(np.zeros((2, 2), np.float32))
    with pytest.raises(TexturingError, match="expected"):
        encode_png(np.zeros((2, 2, 5), np.uint8))
    with pytest.raises(TexturingError, match=r"x.jpg: field .suffix.: unsupported"):
        write_texture(tmp_path / "x.jpg", np.zeros((2, 2, 3)))


def test_exr_keeps_linear_floats(tmp_path):
    import OpenEXR

    rng = np.random.default_rng(1)
    image = rng.random((13, 21, 3)).astype(np.float32) * 4  # above 1: linear light is not clipped
    path = write_texture(tmp_path / "t.exr", image)  # half floats by default
    with OpenEXR.File(str(path)) as f:
        back = np.array(f.channels()["RGB"].pixels)
    assert back.dtype == np.float16 and np.array_equal(back, image.astype(np.float16))
    full = write_texture(tmp_path / "full.exr", image, half=False)
    with OpenEXR.File(str(full)) as f:
        back = np.array(f.channels()["RGB"].pixels)
    assert back.dtype == np.float32 and np.array_equal(back, image)
    png = write_texture(tmp_path / "t.png", image / 4)
    import cv2

    assert np.array_equal(cv2.imread(str(png))[..., ::-1], srgb_to_uint8(image / 4))


def test_transform_up_and_units():
    t = ExportTransform(scale=0.001, up=(0.0, 0.0, 1.0), up_axis="Y")
    assert np.allclose(t.points([[0, 0, 1000.0]]), [[0, 1, 0]])
    assert np.allclose(t.rotation() @ t.rotation().T, np.eye(3)) and np.linalg.det(t.rotation()) > 0
    flip = ExportTransform(up=(0, -1, 0), up_axis="Y")
    assert np.allclose(flip.directions([[0, -1, 0]]), [[0, 1, 0]])
    with pytest.raises(TexturingError, match="up_axis"):
        ExportTransform(up_axis="W").rotation()
    with pytest.raises(TexturingError, match="up"):
        ExportTransform(up=(0, 0, 0)).rotation()


@pytest.mark.parametrize("up_axis", ["Y", "Z", "-Y", "-Z", "X", "-X"])
def test_transform_is_one_rotation_for_every_up_and_front(up_axis):
    """Up onto the file's up axis and the subject's front onto the file's front axis, for any up
    vector, opposite ones included; the 4x4 matrix is the same map as the points."""
    from blender_addon.export.transform import AXES, FRONT_AXES

    rng = np.random.default_rng(3)
    ups = [np.array(a, float) for a in AXES.values()] + list(rng.normal(size=(6, 3)))
    file_up, file_front = np.array(AXES[up_axis], float), np.array(AXES[FRONT_AXES[up_axis]], float)
    for up in ups:
        up = up / np.linalg.norm(up)
        front = np.cross(up, rng.normal(size=3))
        t = ExportTransform(scale=0.001, up=tuple(up), up_axis=up_axis, front=tuple(front))
        r = t.rotation()
        assert np.allclose(r @ r.T, np.eye(3)) and np.linalg.det(r) == pytest.approx(1.0)
        assert np.allclose(r @ up, file_up) and np.allclose(r @ (front / np.linalg.norm(front)), file_front)
        p = rng.normal(size=(5, 3)) * 100
        assert np.allclose((t.matrix() @ np.c_[p, np.ones(5)].T).T[:, :3], t.points(p))
        # without a front (or one along up): still one rotation, defined by the rule, taking up onto the axis
        for bare in (ExportTransform(up=tuple(up), up_axis=up_axis),
                     ExportTransform(up=tuple(up), up_axis=up_axis, front=tuple(3 * up))):
            assert np.allclose(bare.rotation() @ up, file_up)
            assert np.allclose(bare.rotation(), ExportTransform(up=tuple(up), up_axis=up_axis).rotation())
    # the old ambiguity: world up -Y to file +Y. A half turn about the front axis (the face keeps
    # looking at the viewer), not about whatever perpendicular the smallest rotation picked
    half = ExportTransform(up=(0, -1, 0), up_axis="Y").rotation()
    assert np.allclose(half, np.diag([-1.0, -1.0, 1.0]))
    doc = ExportTransform(up=(0, -1, 0), up_axis="Y", front=(0, 0, 1)).to_dict()
    assert np.allclose(doc["file_from_world"], np.diag([-0.001, -0.001, 0.001, 1.0]))
    assert doc["front_axis"] == "Z" and doc["front"] == [0.0, 0.0, 1.0]


@pytest.fixture(scope="module")
def deliverable(tmp_path_factory):
    v, f = face_mesh()
    atlas, surface, cams, photos, result = face_bake()
    out = tmp_path_factory.mktemp("deliver") / "face"
    with open_deliverable(out) as d:
        d.log("test deliverable")
        written = write_textured_model(d, "face", v, f, atlas, result.image)
        write_json(d, "quality.json", {"stats": result.stats})
    return out, written, atlas, result


def test_textures_are_the_float_bake_its_srgb_rendition_and_the_source_map(tmp_path):
    """The EXR holds the blended bake in linear (half) float, not the PNG decoded; the PNG is its
    8-bit sRGB rendition; the source map says which camera each texel came from (issue 20)."""
    import cv2
    import OpenEXR

    v, f = face_mesh()
    atlas, surface, cams, photos, result = face_bake()
    with open_deliverable(tmp_path / "out") as d:
        write_textured_model(d, "face", v, f, atlas, result.image, formats=(), source=result.source)
    textures = tmp_path / "out" / "textures"
    with OpenEXR.File(str(textures / "face_albedo.exr")) as exr:
        back = np.array(exr.channels()["RGB"].pixels)
    assert back.dtype == np.float16 and np.abs(back - result.image).max() <= 1e-3 * np.abs(result.image).max()
    png = cv2.imread(str(textures / "face_albedo.png"))[..., ::-1]
    assert np.array_equal(png, srgb_to_uint8(result.image))
    chart = result.chart
    # far more distinct values than 8 bits could hold (an 8-bit texture decoded has at most 256)
    assert all(len(np.unique(back[..., c][chart])) > 1000 for c in range(3))
    source = cv2.imread(str(textures / "face_source.png"), cv2.IMREAD_UNCHANGED)
    assert np.array_equal(source, result.source)
    legend = result.source_legend()
    assert legend["1"] == "1C" and legend["2"] == "2C" and "filled" in legend["255"]
    assert set(np.unique(source[chart])) <= {1, 2, 255} and (source[~chart] == 0).all()
    assert np.array_equal(source[chart] == 255, ~result.textured[chart])


def test_deliverable_layout(deliverable):
    out, written, atlas, result = deliverable
    assert sorted(p.name for p in out.iterdir()) == sorted(FOLDERS)
    assert sorted(p.name for p in (out / "models").iterdir()) == ["face.mtl", "face.obj", "face.ply"]
    assert sorted(p.name for p in (out / "textures").iterdir()) == ["face_albedo.exr", "face_albedo.png"]
    assert json.loads((out / "metadata" / "quality.json").read_text())["stats"]["resolution"] == 1024
    assert "test deliverable" in (out / "logs" / "process.log").read_text()
    assert not list(out.parent.glob(".tmp-*"))


def test_failed_export_leaves_no_folder(tmp_path):
    out = tmp_path / "half"
    with pytest.raises(RuntimeError), open_deliverable(out) as d:
        (d.folder("models") / "x.obj").write_text("v 0 0 0\n")
        raise RuntimeError("interrupted")
    assert not out.exists() and not list(tmp_path.iterdir())


def test_obj_reads_back_with_trimesh(deliverable):
    import trimesh

    out, written, atlas, result = deliverable
    v, f = face_mesh()
    mesh = trimesh.load(out / "models" / "face.obj", process=False)
    # one vertex per (position, uv) pair: the atlas vertices
    assert len(mesh.vertices) == len(atlas.uv) and len(mesh.faces) == len(f)
    expected = np.hstack([ExportTransform().points(v)[atlas.vertex_map], atlas.uv])
    got = np.hstack([mesh.vertices, mesh.visual.uv])
    assert np.allclose(np.sort(expected, axis=0), np.sort(got, axis=0), atol=2e-6)
    image = mesh.visual.material.image
    assert image is not None and image.size == (1024, 1024)
    png = np.asarray(image.convert("RGB"))
    assert np.array_equal(png, srgb_to_uint8(result.image))


def test_ply_reads_back_with_plyfile(deliverable):
    from plyfile import PlyData

    out, written, atlas, result = deliverable
    v, f = face_mesh()
    ply = PlyData.read(str(out / "models" / "face.ply"))
    vert = ply["vertex"]
    assert vert.count == len(v)
    assert np.allclose(np.stack([vert["x"], vert["y"], vert["z"]], 1), v * 0.001, atol=1e-6)
    colours = np.stack([vert["red"], vert["green"], vert["blue"]], 1)
    assert np.array_equal(colours, srgb_to_uint8(vertex_colours(atlas, result.image, len(v))))
    assert np.array_equal(np.stack(ply["face"]["vertex_indices"]), f)
    assert np.abs(np.linalg.norm(np.stack([vert["nx"], vert["ny"], vert["nz"]], 1), axis=1) - 1).max() < 1e-5
    # colours are the texture's: skin tones where the cameras saw the face
    assert 100 < np.median(colours[:, 0]) < 230
