"""The sample generator itself: runs Blender Cycles end to end on a tiny capture, and its subjects."""
from pathlib import Path

import cv2
import numpy as np
import pytest

from colmap_bridge.exr import read_exr
from colmap_bridge.meshio import read_mesh, read_ply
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
                       textureless=True, renderer="raster")  # the Cycles shading without Blender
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


def _corner_distortion_px(cam) -> float:
    """How far lens distortion moves the image corner from where a pinhole would put it."""
    xn = cam.pixels_to_normalized(np.array([[0.0, 0.0]]))[0]
    pinhole = cam.K @ np.array([xn[0], xn[1], 1.0])
    return float(np.hypot(pinhole[0], pinhole[1]))


def test_defaults_place_the_sample_rig():
    from samples.generator.generate import rig_cameras
    from samples.synthetic import face_rig

    legacy = face_rig(width=1280, height=1024, fx=2600.0, corner_distortion_px=6.0, seed=0)
    for new, old in zip(rig_cameras(SampleSettings()), legacy):
        assert new.name == old.name
        assert np.array_equal(new.rotation, old.rotation) and np.array_equal(new.translation, old.translation)
        assert (new.fx, new.fy, new.cx, new.cy) == (old.fx, old.fy, old.cx, old.cy)


def test_rig_options_place_the_cameras():
    from samples.generator.generate import rig_cameras

    baseline = 2 * 1050 * np.tan(np.radians(8.5))  # A and B at +-8.5 deg around a midpoint
    s = SampleSettings(distance_mm=1050.0, azimuth_deg=40.0, pair_baseline_mm=baseline, pair_tilt_deg=3.0,
                       focal_px=3100.0, principal_offset_px=(30.0, -20.0), principal_spread_px=0.0,
                       corner_distortion_px=15.0)
    cams = {c.name: c for c in rig_cameras(s)}
    for pod, sign in (("1", -1), ("2", 1)):
        a, b = cams[f"{pod}A"], cams[f"{pod}B"]
        for c in (a, b):
            assert np.hypot(c.center[0], c.center[2]) == pytest.approx(1050.0)
            assert np.degrees(np.arctan2(c.center[0], c.center[2])) == pytest.approx(sign * 40.0)
            assert abs(c.fx / 3100.0 - 1) < 0.03
            assert (c.cx - 640, c.cy - 512) == (pytest.approx(30.0), pytest.approx(-20.0))
            assert 13.0 < _corner_distortion_px(c) < 17.0
        assert a.center[1] - b.center[1] == pytest.approx(baseline)
        assert (a.center[1] + b.center[1]) / 2 == pytest.approx(1050 * np.tan(np.radians(3.0)))


def test_hard_face_hides_more_of_its_front_from_the_stereo_cameras(tmp_path):
    share = {}
    for subject in ("face", "face_hard"):
        s = SampleSettings(subject=subject, width=640, height=512, markers=0)
        generate(tmp_path / subject, s, render=False)
        ply = read_ply(tmp_path / subject / "ground_truth" / "frame_000" / "mesh.ply")
        v = np.stack([ply["vertex"][k] for k in "xyz"], axis=1)
        f = ply["face"]["vertex_indices"].astype(np.int64)
        front = v[f].mean(axis=1)[:, 2] > 20  # the face side of the head
        share[subject] = float(np.mean(ply["face"]["stereo_views"][front] < 2))
    # nostrils, the underside of the brow ridge, behind the ears: one stereo camera or none
    # (measured: 3.1 % of the face's front, 4.4 % of the hard face's)
    assert share["face_hard"] > 1.25 * share["face"], share


def test_raster_renderer_reproduces_the_committed_cycles_sample():
    from samples.generator.generate import LIGHT_DIR, SPECKLE_SIZE, projectors_of, rig_cameras, speckle_pattern
    from samples.generator.ground_truth import settings_of
    from samples.generator.rasterized import Scene, render_linear
    from samples.generator.subjects import vertex_albedo

    sample = Path(__file__).resolve().parents[1] / "samples" / "face_rig"
    s = settings_of(sample)
    v, f = SUBJECTS[s.subject]()
    proj = projectors_of(s)
    scene = Scene(v, f, albedo=vertex_albedo(v, s.seed), light_dir=LIGHT_DIR, projectors=proj,
                  patterns=[speckle_pattern(SPECKLE_SIZE, s.seed * 100 + k, s.speckle_blur()) for k in range(len(proj))])
    cam = {c.name: c for c in rig_cameras(s)}["1A"]
    ours = np.clip(render_linear(cam, scene, colour=False)[..., 0] * 255, 0, 255)
    cycles = cv2.imread(str(sample / "frame_000" / "STEREO_1A_000.png"), cv2.IMREAD_GRAYSCALE).astype(float)
    fg = (ours > 5) | (cycles > 5)
    diff = np.abs(ours - cycles)[fg]
    assert np.median(diff) <= 1.5 and np.percentile(diff, 95) <= 4.0  # the sample's noise is 1 DN
    assert np.corrcoef(ours[fg], cycles[fg])[0, 1] > 0.995


def _speckle_width_px(image: np.ndarray) -> float:
    """Half-width at half maximum of the image's autocorrelation along rows, in pixels."""
    crop = image[image.shape[0] // 3: 2 * image.shape[0] // 3, image.shape[1] // 3: 2 * image.shape[1] // 3]
    crop = crop - cv2.GaussianBlur(crop, (0, 0), 8)  # the shading, not the speckle
    spec = np.abs(np.fft.rfft(crop, axis=1)) ** 2
    ac = np.fft.irfft(spec.mean(axis=0))
    ac /= ac[0]
    return float(np.argmax(ac < 0.5))


def test_speckle_scale_contrast_and_skin_change_the_stereo_images():
    from samples.generator.generate import SPECKLE_SIZE, projectors_of, rig_cameras, speckle_pattern
    from samples.generator.rasterized import Scene, render_linear

    v, f = SUBJECTS["face"]()

    def render(**kw):
        s = SampleSettings(width=320, height=256, **kw)
        proj = projectors_of(s)
        scene = Scene(v, f, projectors=proj, grey=s.skin_grey, contrast=s.speckle_contrast,
                      falloff=s.projector_falloff,
                      patterns=[speckle_pattern(SPECKLE_SIZE, k, s.speckle_blur()) for k in range(len(proj))])
        return render_linear(rig_cameras(s)[0], scene, colour=False)[..., 0]

    fine, coarse = render(speckle_px=1.0), render(speckle_px=3.0)
    assert _speckle_width_px(coarse) >= 2 * _speckle_width_px(fine)
    dark = render(speckle_px=1.0, skin_grey=0.3, speckle_contrast=0.5)
    fg = cv2.erode((fine > 0.05).astype(np.uint8), np.ones((9, 9), np.uint8)) > 0

    def local_contrast(im):
        return np.std((im - cv2.GaussianBlur(im, (0, 0), 4))[fg]) / np.mean(im[fg])

    # grey 0.3 of 0.8 with a brighter dark speckle (0.5 of 0.15): about half as bright, half the contrast
    assert dark[fg].mean() < 0.6 * fine[fg].mean()
    assert local_contrast(dark) < 0.7 * local_contrast(fine)
    falloff = render(speckle_px=1.0, projector_falloff=2.0)
    assert np.array_equal(falloff > 0, fine > 0) and not np.allclose(falloff, fine)


def _texture_at_vertices(out: Path, name: str, frame: str):
    """(vertex ids, linear RGB sampled from the texture photo there) for posed vertices that camera
    ``name`` sees frontally and unoccluded (its ground-truth depth map agrees)."""
    from blender_addon.texturing.image import bilinear, photo_to_linear
    from colmap_bridge.calibration import read_calibration
    from samples.generator.rasterized import vertex_normals

    cam = read_calibration(out / "calib" / f"calib_{name}.tka")[0]
    v, f = read_mesh(out / "ground_truth" / f"frame_{frame}" / "mesh.ply")
    uv, z = cam.project(v)
    view = cam.center - v
    facing = (vertex_normals(v, f) * view).sum(axis=1) / np.linalg.norm(view, axis=1) > 0.6
    depth = read_exr(out / "ground_truth" / f"frame_{frame}" / f"depth_{name}.exr")
    inside = cam.in_image(uv, margin=3) & facing
    col, row = uv[:, 0].astype(int).clip(0, cam.width - 1), uv[:, 1].astype(int).clip(0, cam.height - 1)
    seen = inside & (np.abs(depth[row, col] - z) < 1.0)
    photo = photo_to_linear(cv2.imread(str(out / f"frame_{frame}" / f"TEXTURE_{name}_{frame}.png"))[..., ::-1])
    ids = np.flatnonzero(seen)
    return ids, bilinear(photo, uv[ids] + 0.5), v, f  # the bridge's pixel centres are at integers


def test_detailed_albedo_is_what_the_colour_cameras_see_and_leaves_the_stereo_images_alone(tmp_path):
    from blender_addon.texturing.image import linear_to_srgb
    from samples.generator.albedo import skin_albedo, texture_truth

    common = dict(width=320, height=256, renderer="raster", image_format="png", markers=0, frames=2)
    plain = generate(tmp_path / "plain", SampleSettings(**common))
    detailed = generate(tmp_path / "detailed", SampleSettings(**common, albedo="detailed", albedo_detail=4.0))
    for frame in ("000", "001"):
        for name in ("1A", "1B", "2A", "2B"):
            rel = f"frame_{frame}/STEREO_{name}_{frame}.png"
            assert (plain / rel).read_bytes() == (detailed / rel).read_bytes(), rel
    assert not (plain / "ground_truth" / "texture.json").exists()
    psnr = lambda a, b: 10 * np.log10(1 / np.mean((linear_to_srgb(a) - linear_to_srgb(b)) ** 2))  # noqa: E731
    for frame in ("000", "001"):
        truth = texture_truth(detailed, frame)
        for name in ("1C", "2C"):
            ids, seen, v, f = _texture_at_vertices(detailed, name, frame)
            assert len(ids) > 2000
            face_of = np.full(len(v), -1)
            face_of[f[:, 0]] = np.arange(len(f))  # a triangle whose first corner is the vertex
            good = face_of[ids] >= 0
            tri, got = face_of[ids][good], seen[good]
            onehot = np.eye(3)
            want = truth(tri, np.tile(onehot[0], (len(tri), 1)))
            # the photo is the truth at the vertex up to its pixel's box filter, noise and 8 bits
            assert psnr(got, want) > 32.0, (frame, name, psnr(got, want))
            # detail the triangles cannot carry: inside a triangle the truth is not its corners' blend
            # (measured 0.0045 at this detail x4, 0.008 over the head at the sample's x1)
            b = np.random.default_rng(1).dirichlet(np.ones(3), len(tri))
            corners = sum(b[:, k, None] * truth(tri, np.tile(onehot[k], (len(tri), 1))) for k in range(3))
            assert np.mean(np.abs(truth(tri, b) - corners)) > 0.003
        if frame == "001":  # the albedo moves with the skin: on the posed points it would be wrong
            rest = read_mesh(detailed / "ground_truth" / "frame_000" / "mesh.ply")[0][ids][good]
            light = want / skin_albedo(rest, 4.0)  # the key light's factor at each point
            wrong = skin_albedo(v[ids][good], 4.0) * light
            assert psnr(got, wrong) < psnr(got, want) - 3.0, (psnr(got, wrong), psnr(got, want))
