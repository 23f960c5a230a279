"""GLB and glTF from Blender's exporter pass the Khronos glTF validator; Blender's OBJ/PLY
exporters read back with trimesh/plyfile."""
from __future__ import annotations

import json

import numpy as np
import pytest

from .fixtures.gltf_validator import VALIDATOR_VERSION, validate, validator  # noqa: F401 (the validator fixture)
from .texture_fixtures import face_bake, face_mesh

bpy = pytest.importorskip("bpy")

@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    from blender_addon.blender.export import export_deliverable
    from blender_addon.export.deliverable import metadata_documents
    from blender_addon.export.transform import ExportTransform
    from blender_addon.texturing import TextureOptions

    v, f = face_mesh()
    atlas, surface, cams, photos, result = face_bake()
    bpy.ops.wm.read_factory_settings(use_empty=True)
    out = tmp_path_factory.mktemp("gltf") / "face"
    transform = ExportTransform(scale=0.001)
    docs = metadata_documents(cams, TextureOptions().to_dict(), {"bake": result.stats}, transform)
    written = export_deliverable(out, "face", v, f, atlas, result.image, transform=transform, metadata=docs)
    return out, written


def test_deliverable_holds_every_format_and_the_metadata(exported):
    out, written = exported
    files = sorted(str(p.relative_to(out)) for p in out.rglob("*") if p.is_file())
    for expected in ("models/face.glb", "models/face.obj", "models/face.mtl", "models/face.ply",
                     "models/gltf/face.gltf", "models/gltf/face.bin", "textures/face_albedo.png",
                     "textures/face_albedo.exr", "metadata/calibration.json", "metadata/parameters.json",
                     "metadata/quality.json", "logs/process.log"):
        assert expected in files, files
    calib = json.loads((out / "metadata" / "calibration.json").read_text())
    assert [c["name"] for c in calib["cameras"]] == ["1C", "2C"] and calib["units"] == "mm"
    assert json.loads((out / "metadata" / "parameters.json").read_text())["export"]["scale"] == 0.001
    assert "glTF exporter" in (out / "logs" / "process.log").read_text()
    assert not [p for p in out.parent.iterdir() if p.name.startswith(".")]


def test_glb_and_gltf_pass_the_khronos_validator(validator, exported):
    out, written = exported
    assert written["glb"] == out / "models" / "face.glb"
    assert written["gltf"] == out / "models" / "gltf" / "face.gltf"
    reports = {}
    for key in ("glb", "gltf"):
        report = validate(validator, written[key])
        issues = report["issues"]
        reports[key] = {k: issues[k] for k in ("numErrors", "numWarnings", "numInfos", "numHints")}
        assert issues["numErrors"] == 0, issues["messages"]
        assert report["info"]["resources"], report["info"]
    print("gltf-validator", VALIDATOR_VERSION, json.dumps(reports))


def test_gltf_is_unlit_textured_and_in_metres(exported):
    out, written = exported
    v, _ = face_mesh()
    doc = json.loads(written["gltf"].read_text())
    assert "KHR_materials_unlit" in doc["extensionsUsed"]
    mat = doc["materials"][0]
    assert "KHR_materials_unlit" in mat["extensions"] and "baseColorTexture" in mat["pbrMetallicRoughness"]
    image = out / "models" / "gltf" / doc["images"][0]["uri"]
    assert image.is_file()
    prim = doc["meshes"][0]["primitives"][0]
    pos = doc["accessors"][prim["attributes"]["POSITION"]]
    assert "TEXCOORD_0" in prim["attributes"]
    scale = np.asarray(doc["nodes"][0].get("scale", [1, 1, 1]))
    extent = (np.asarray(pos["max"]) - np.asarray(pos["min"])) * scale
    # the head is ~150 x 210 x 190 mm: in metres, y up (the sample's world up is +y)
    assert np.allclose(np.sort(extent), np.sort(np.ptp(v, axis=0) / 1000), rtol=1e-3)
    assert extent[1] == pytest.approx(np.ptp(v[:, 1]) / 1000, rel=1e-3)


def test_blender_obj_and_ply_exporters_read_back(tmp_path):
    import trimesh
    from plyfile import PlyData

    from blender_addon.blender.export import export_obj, export_ply
    from blender_addon.blender.images import load_image
    from blender_addon.blender.meshes import textured_object
    from blender_addon.export.images import write_texture

    v, f = face_mesh()
    atlas, surface, cams, photos, result = face_bake()
    bpy.ops.wm.read_factory_settings(use_empty=True)
    png = write_texture(tmp_path / "tex" / "albedo.png", result.image)
    obj = textured_object("face", v[atlas.vertex_map], atlas.faces, atlas.corner_uv, load_image(png))
    path = export_obj(obj, tmp_path / "obj" / "face.obj", scale=0.001)
    mesh = trimesh.load(path, process=False)
    assert len(mesh.faces) == len(f) and len(mesh.vertices) == len(atlas.uv)
    assert mesh.visual.material.image.size == (1024, 1024)
    assert np.ptp(mesh.vertices, axis=0).max() == pytest.approx(np.ptp(v, axis=0).max() / 1000, rel=1e-3)
    ply = PlyData.read(str(export_ply(obj, tmp_path / "ply" / "face.ply", scale=0.001)))
    assert ply["face"].count == len(f) and ply["vertex"].count >= len(v)
    assert {"s", "t"} <= {p.name for p in ply["vertex"].properties}
