"""How far a textureless capture's photo hull lies from its surface: the spread of the stereo
cameras' values at points d mm off the true surface along its normal (true visibility from the
ground-truth depth maps), single pixels and patch means, and where an ideal carve that stops at
the outermost consistent offset would stop, per threshold (grey levels).

    .venv/bin/python benchmarks/bench_carve_profile.py [SAMPLE]   (default: the textureless variant
        bench_volume.py renders into build/samples/face_textureless_640x512)

README's textureless carving paragraph quotes it.
"""
import sys
from pathlib import Path
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
import cv2, numpy as np
from benchmarks.bench_volume import undistort, ground_truth
from colmap_bridge.calibration import read_calibration
from colmap_bridge.evaluate.distance import sample_surface
from colmap_bridge.volume.raster import rasterize
S = Path(sys.argv[1]) if len(sys.argv) > 1 else Path(__file__).resolve().parents[1] / 'build' / 'samples' / 'face_textureless_640x512'
cams = {}
for f in sorted((S / 'calib').glob('*.tka')):
    for c in read_calibration(f):
        cams[c.name] = c
pins, imgs = [], []
for n in ['1A', '1B', '2A', '2B']:
    p = next((S / 'frame_000').glob(f'STEREO_{n}_*'))
    pin, img = undistort(cams[n], cv2.imread(str(p), cv2.IMREAD_UNCHANGED))
    pins.append(pin); imgs.append(img.astype(np.float32))
verts, faces, views = ground_truth(S)
tn = np.cross(verts[faces[:, 1]] - verts[faces[:, 0]], verts[faces[:, 2]] - verts[faces[:, 0]])
tn /= np.linalg.norm(tn, axis=1, keepdims=True)
if np.sum(tn * (verts[faces].mean(1) - verts.mean(0))) < 0: tn = -tn
sel = np.nonzero(views >= 2)[0]
pts, tri = sample_surface(verts, faces[sel], 1.0)[:2]
nrm = tn[sel][tri]
rng = np.random.default_rng(0); k = rng.permutation(len(pts))[:6000]; pts, nrm = pts[k], nrm[k]
depth = [rasterize(p, verts, faces)[0] for p in pins]
def sample(img, uv):
    return cv2.remap(img, (uv[:, 0] - 0.5).astype(np.float32)[None], (uv[:, 1] - 0.5).astype(np.float32)[None], cv2.INTER_LINEAR)[0]
ds = np.arange(-1.0, 8.01, 0.25)
for patch in (1, 3, 5, 7):
    bl = [cv2.blur(i, (patch, patch)) if patch > 1 else i for i in imgs]
    spread = np.full((len(ds), len(pts)), np.nan)
    sat0 = None
    for a, d in enumerate(ds):
        X = pts + d * nrm
        vals, vis = [], []
        for pin, im, dm in zip(pins, bl, depth):
            uv, z = pin.project(X)
            ok = (z > 0) & (uv[:, 0] >= 1) & (uv[:, 1] >= 1) & (uv[:, 0] < pin.width - 1) & (uv[:, 1] < pin.height - 1)
            uvc = np.clip(uv, 0, [pin.width - 1, pin.height - 1])
            gd = dm[uvc[:, 1].astype(int), uvc[:, 0].astype(int)]
            ok &= (gd > 0) & (z <= gd + 0.5 + max(-d, 0))
            vals.append(sample(im, uvc)); vis.append(ok)
        vals, vis = np.array(vals), np.array(vis)
        n = vis.sum(0)
        m = np.where(vis, vals, 0).sum(0) / np.maximum(n, 1)
        v = np.where(vis, (vals - m) ** 2, 0).sum(0) / np.maximum(n, 1)
        spread[a] = np.where(n >= 2, np.sqrt(v), np.nan)
        if d == 0:
            sat0 = np.where(vis, vals, 0).max(0) >= 250
            nv0 = n
    ok = np.isfinite(spread[ds == 0][0])
    print(f'patch {patch}: median spread (DN) at d=' + ' '.join(f'{d:g}:{np.nanmedian(spread[a][ok]):.2f}' for a, d in enumerate(ds) if d in (-1, -0.5, 0, 0.25, 0.5, 1, 2, 3, 5, 8)))
    for thr in (5.1, 3.0, 2.0, 1.0, 0.5):
        # carving from outside stops at the outermost consistent offset
        cons = spread <= thr
        cons[np.isnan(spread)] = True
        idx = np.where(cons.any(0), len(ds) - 1 - np.argmax(cons[::-1], axis=0), 0)
        stop = ds[idx]
        good = ok & (np.abs(stop) <= 1.0)
        print(f'   thr {thr:4.1f} DN: stop within 1 mm {100*good[ok].mean():.1f} % (unsaturated {100*good[ok & ~sat0].mean():.1f} %), '
              f'stop > 1 mm out {100*(stop[ok] > 1).mean():.1f} %, < -1 mm (through) {100*(stop[ok] < -1).mean():.1f} %; saturated {100*sat0[ok].mean():.1f} %', flush=True)
