"""GLB and glTF from Blender's exporter pass the Khronos glTF validator; Blender's OBJ/PLY
exporters read back with trimesh/plyfile."""
from __future__ import annotations

import json

import numpy as np
import pytest

from .fixtures.gltf_validator import VALIDATOR_VERSION, validate, validator  # noqa: F401 (the validator fixture)
from .fixtures.texture_scene import face_bake, face_mesh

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


def read_glb(path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(positions (n,3), normals (n,3), triangles (m,3)) of a GLB's first mesh, node transform applied:
    the container parsed by hand (12-byte header, JSON chunk, BIN chunk), no glTF library."""
    import struct

    data = path.read_bytes()
    magic, version, length = struct.unpack_from("<4sII", data, 0)
    assert magic == b"glTF" and version == 2 and length == len(data)
    json_len, json_type = struct.unpack_from("<I4s", data, 12)
    doc = json.loads(data[20:20 + json_len])
    bin_len, bin_type = struct.unpack_from("<I4s", data, 20 + json_len)
    assert json_type == b"JSON" and bin_type == b"BIN\0"
    blob = data[28 + json_len:28 + json_len + bin_len]

    def accessor(i):
        acc = doc["accessors"][i]
        view = doc["bufferViews"][acc["bufferView"]]
        dtype = {5126: np.float32, 5125: np.uint32, 5123: np.uint16}[acc["componentType"]]
        width = {"VEC3": 3, "VEC2": 2, "SCALAR": 1}[acc["type"]]
        start = view.get("byteOffset", 0) + acc.get("byteOffset", 0)
        return np.frombuffer(blob, dtype, acc["count"] * width, start).reshape(acc["count"], width)

    prim = doc["meshes"][0]["primitives"][0]
    node = next(n for n in doc["nodes"] if "mesh" in n)
    m = np.eye(4)
    if "matrix" in node:
        m = np.asarray(node["matrix"]).reshape(4, 4).T
    else:
        x, y, z, w = node.get("rotation", [0, 0, 0, 1])
        rot = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
        m[:3, :3] = rot * np.asarray(node.get("scale", [1, 1, 1]))
        m[:3, 3] = node.get("translation", [0, 0, 0])
    pos = accessor(prim["attributes"]["POSITION"]).astype(np.float64) @ m[:3, :3].T + m[:3, 3]
    nrm = accessor(prim["attributes"]["NORMAL"]).astype(np.float64) @ m[:3, :3].T
    return pos, nrm / np.linalg.norm(nrm, axis=1, keepdims=True), accessor(prim["indices"]).reshape(-1, 3).astype(np.int64)


def read_obj(path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(positions, normals per position, triangles) of an OBJ with v/vt/vn faces, parsed by hand."""
    v, vn, faces, normal_of = [], [], [], {}
    for line in path.read_text().splitlines():
        parts = line.split()
        if not parts:
            continue
        if parts[0] == "v":
            v.append([float(x) for x in parts[1:4]])
        elif parts[0] == "vn":
            vn.append([float(x) for x in parts[1:4]])
        elif parts[0] == "f":
            corners = [c.split("/") for c in parts[1:4]]
            faces.append([int(c[0]) - 1 for c in corners])
            for c in corners:
                normal_of[int(c[0]) - 1] = int(c[2]) - 1
    v = np.asarray(v)
    normals = np.asarray(vn)[[normal_of[i] for i in range(len(v))]]
    return v, normals, np.asarray(faces)


def _mean_facing(points, faces):
    n = np.cross(points[faces[:, 1]] - points[faces[:, 0]], points[faces[:, 2]] - points[faces[:, 0]]).sum(axis=0)
    return n / np.linalg.norm(n)


@pytest.mark.parametrize("up,front,up_axis", [((0, 1, 0), (0, 0, 1), "Y"), ((0, -1, 0), (0, 0, 1), "Y"),
                                              ((0, 0, 1), (0, -1, 0), "Y"), ((1, 0, 0), (0, 0, 1), "Z"),
                                              ((0, -1, 0), (0, 0, 1), "-Y"), ((0, 0, -1), (1, 0, 0), "Y")])
def test_every_file_holds_the_same_coordinates_and_faces_the_same_way(up, front, up_axis, tmp_path):
    """OBJ, PLY and GLB read back (by hand, plyfile) hold the transform's coordinates, wind their
    triangles the same way, and their normals agree; parameters.json holds the 4x4 that maps them."""
    from plyfile import PlyData
    from scipy.spatial import cKDTree

    from blender_addon.blender.export import export_deliverable
    from blender_addon.export.transform import ExportTransform
    from blender_addon.texturing.atlas import AtlasOptions, make_atlas
    from samples.generator.subjects import sphere_grid

    d, f = sphere_grid(12, 24)
    cap = d[f].mean(axis=1)[:, 2] > 0.3  # a dome facing +z (towards the cameras), wound outwards
    v = d * 80.0
    keep = np.unique(f[cap])
    remap = np.full(len(v), -1)
    remap[keep] = np.arange(len(keep))
    v, f = v[keep], remap[f[cap]][:, ::-1]  # the grid winds inwards
    z, fr = np.array([0.0, 0, 1]), np.asarray(front, float)  # turn the dome from +z to face ``front``
    axis = np.cross(z, fr)
    turn = np.eye(3) + np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]]) * 1.0
    turn = turn + (turn - np.eye(3)) @ (turn - np.eye(3)) / (1 + z @ fr) if z @ fr > -0.5 else np.diag([1.0, -1, -1])
    v = v @ turn.T
    atlas = make_atlas(v, f, AtlasOptions(resolution=64, padding=2))
    image = np.full((64, 64, 3), 0.4, np.float32)
    transform = ExportTransform(scale=0.001, up=up, up_axis=up_axis, front=front)
    bpy.ops.wm.read_factory_settings(use_empty=True)
    out = tmp_path / "out"
    export_deliverable(out, "dome", v, f, atlas, image, transform=transform, formats=("obj", "ply", "glb"),
                       metadata={"parameters.json": {"export": transform.to_dict()}})
    matrix = np.asarray(json.loads((out / "metadata" / "parameters.json").read_text())["export"]["file_from_world"])
    expected = (matrix @ np.c_[v, np.ones(len(v))].T).T[:, :3]
    facing = _mean_facing(expected, f)
    file_front = np.asarray({"Y": (0, 0, 1), "-Y": (0, 0, 1), "Z": (0, -1, 0)}[up_axis], float)
    assert facing @ file_front > 0.95  # the dome looks along the file's front axis, whatever the world's up
    from blender_addon.texturing.surface import vertex_normals

    winding = vertex_normals(expected, f)
    obj_v, obj_n, obj_f = read_obj(out / "models" / "dome.obj")
    ply = PlyData.read(str(out / "models" / "dome.ply"))
    ply_v = np.stack([ply["vertex"][c] for c in "xyz"], axis=1).astype(np.float64)
    ply_n = np.stack([ply["vertex"][c] for c in ("nx", "ny", "nz")], axis=1).astype(np.float64)
    ply_f = np.stack(ply["face"]["vertex_indices"]).astype(np.int64)
    glb_v, glb_n, glb_f = read_glb(out / "models" / "dome.glb")
    assert np.abs(ply_v - expected).max() < 1e-6 and np.array_equal(ply_f, f)
    for name, (pos, nrm, tris) in {"obj": (obj_v, obj_n, obj_f), "ply": (ply_v, ply_n, ply_f),
                                   "glb": (glb_v, glb_n, glb_f)}.items():
        dist, nearest = cKDTree(expected).query(pos)
        assert dist.max() < 1e-6, name  # every file vertex is a transformed world vertex
        assert len(np.unique(nearest)) == len(expected), name  # and every world vertex is in the file
        assert _mean_facing(pos, tris) @ facing > 0.999, name  # same winding
        # normals as the winding says, vertex by vertex
        assert np.einsum("ij,ij->i", nrm, winding[nearest]).min() > 0.9, name
