"""The sample generator itself: runs Blender Cycles end to end on a tiny capture, and its subjects."""
import cv2
import numpy as np

from colmap_bridge.exr import read_exr
from colmap_bridge.meshio import read_mesh
from colmap_bridge.rig import load_capture
from samples.generator.generate import SampleSettings, generate
from samples.generator.subjects import SUBJECTS


def test_tiny_render_of_the_second_subject(tmp_path):
    s = SampleSettings(subject="blob", width=192, height=160, samples=4, markers=4, frames=2, image_format="bmp")
    out = generate(tmp_path / "cap", s)
    capture = load_capture(out)
    assert [f.key for f in capture.frames] == ["000", "001"]
    assert capture.frames[0].images["1A"].name == "STEREO_1A_000.bmp"
    for name in ("1A", "2C"):
        prefix = "TEXTURE" if name.endswith("C") else "STEREO"
        img = cv2.imread(str(out / "frame_000" / f"{prefix}_{name}_000.bmp"), cv2.IMREAD_UNCHANGED)
        assert img.shape[:2] == (160, 192) and img.ndim == (3 if name.endswith("C") else 2)
        depth = read_exr(out / "ground_truth" / "frame_000" / f"depth_{name}.exr")
        fg = (img if img.ndim == 2 else img.max(axis=2)) > 5
        assert (fg & (depth > 0)).sum() / (fg | (depth > 0)).sum() > 0.95
    # the subject moves a little between frames
    v0, _ = read_mesh(out / "ground_truth" / "frame_000" / "mesh.ply")
    v1, _ = read_mesh(out / "ground_truth" / "frame_001" / "mesh.ply")
    assert 0.5 < np.linalg.norm(v1 - v0, axis=1).mean() < 10


def test_subjects_are_different_closed_shapes():
    shapes = {name: make() for name, make in SUBJECTS.items()}
    for v, f in shapes.values():
        edges = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
        _, counts = np.unique(edges, axis=0, return_counts=True)
        assert np.all(counts == 2)  # closed and manifold: every edge has two faces
    (vf, _), (vb, _) = shapes["face"], shapes["blob"]
    assert np.abs(vf - vb).max() > 20


def test_textureless_variant_has_no_speckle_and_one_albedo(tmp_path):
    s = SampleSettings(subject="blob", width=192, height=160, samples=4, markers=4, image_format="png",
                       textureless=True)
    out = generate(tmp_path / "cap", s)
    for name in ("1A", "2B"):
        img = cv2.imread(str(out / "frame_000" / f"STEREO_{name}_000.png"), cv2.IMREAD_UNCHANGED).astype(np.float32)
        depth = read_exr(out / "ground_truth" / "frame_000" / f"depth_{name}.exr")
        inner = cv2.erode((depth > 0).astype(np.uint8), np.ones((9, 9), np.uint8)) > 0
        assert inner.sum() > 500
        # only smooth shading is left: what a blur removes is the images' noise (1 DN; robust spread,
        # the edges of the lamps' beams aside), where the speckle's dots leave 14 DN (measured on the
        # committed sample)
        detail = (img - cv2.GaussianBlur(img, (0, 0), 2.0))[inner]
        assert 1.4826 * np.median(np.abs(detail)) < 2.5, name
        assert np.mean(np.abs(detail) > 6.0) < 0.1, name
        assert img[inner].mean() > 20  # lit by the projectors' plain light
    colour = cv2.imread(str(out / "frame_000" / "TEXTURE_2C_000.png")).astype(np.float32)
    depth = read_exr(out / "ground_truth" / "frame_000" / "depth_2C.exr")
    inner = cv2.erode((depth > 0).astype(np.uint8), np.ones((9, 9), np.uint8)) > 0
    chroma = colour[inner] / np.maximum(colour[inner].sum(axis=1, keepdims=True), 1)
    assert np.all(chroma.std(axis=0) < 0.01)  # one albedo: shading changes brightness, not hue
