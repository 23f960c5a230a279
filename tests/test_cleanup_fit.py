"""The compiled neighbourhood fits of the cloud cleanup against the textbook batched numpy forms
(eigen-decomposition of the scatter matrix, normal equations of the quadric solved by LAPACK)."""
import numpy as np
from scipy.spatial import cKDTree

from colmap_bridge.fusion.cleanup import plane_normals, quadric_offsets


def _textbook(xyz, k):
    d, idx = cKDTree(xyz).query(xyz, k=k + 1)
    nb = xyz[idx[:, 1:]]
    centred = nb - nb.mean(axis=1, keepdims=True)
    n = np.linalg.eigh(np.einsum("nki,nkj->nij", centred, centred))[1][:, :, 0]
    helper = np.where(np.abs(n[:, [0]]) < 0.9, np.array([[1.0, 0, 0]]), np.array([[0, 1.0, 0]]))
    t1 = np.cross(n, helper)
    t1 /= np.linalg.norm(t1, axis=1, keepdims=True)
    rel = nb - xyz[:, None]
    u, v, h = (np.einsum("pkc,pc->pk", rel, a) for a in (t1, np.cross(n, t1), n))
    scale = np.sqrt(np.mean(u * u + v * v, axis=1))[:, None] + 1e-9
    u, v = u / scale, v / scale
    A = np.stack([np.ones_like(u), u, v, u * u, u * v, v * v], axis=-1)
    At = A.transpose(0, 2, 1)
    coef = np.linalg.solve(At @ A + 1e-6 * np.eye(6), At @ h[..., None])[..., 0]
    return coef[:, 0], n


def _curved_patch(seed=3, n=4000):
    rng = np.random.default_rng(seed)
    uv = rng.uniform(-10, 10, (n, 2))
    z = 0.02 * uv[:, 0] ** 2 - 0.015 * uv[:, 0] * uv[:, 1] + 0.03 * uv[:, 1] ** 2 + rng.normal(0, 0.05, n)
    pts = np.column_stack([uv, z])
    # an arbitrary orientation, so no axis of the frame is special
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    return pts @ q.T + np.array([5.0, -300.0, 900.0]), q


def test_quadric_heights_and_normals_match_the_textbook_fit():
    xyz, _ = _curved_patch()
    height, normals, spread = quadric_offsets(xyz, 24)
    ref_h, ref_n = _textbook(xyz, 24)
    sign = np.sign(np.einsum("ij,ij->i", normals, ref_n))
    assert np.all(np.abs(sign) == 1)
    np.testing.assert_allclose(height * sign, ref_h, atol=1e-9)
    assert np.abs(np.einsum("ij,ij->i", normals, ref_n)).min() > 1 - 1e-9
    assert np.all(spread > 0)


def test_plane_normals_are_the_smallest_axis_of_the_neighbourhood():
    xyz, q = _curved_patch(seed=5)
    normals = plane_normals(xyz, 16)
    d, idx = cKDTree(xyz).query(xyz, k=16)
    centred = xyz[idx] - xyz[idx].mean(axis=1, keepdims=True)
    ref = np.linalg.eigh(np.einsum("nki,nkj->nij", centred, centred))[1][:, :, 0]
    assert np.abs(np.einsum("ij,ij->i", normals, ref)).min() > 1 - 1e-9
    np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0, atol=1e-12)
    # and they follow the surface: near the patch's centre the normal is the frame's third axis
    centre = np.linalg.norm((xyz - xyz.mean(axis=0)) @ q[:, :2], axis=1) < 2
    along = np.abs(normals[centre] @ q[:, 2])
    assert along.mean() > 0.99 and along.min() > 0.9  # 0.05 mm noise over ~2 mm neighbourhoods


def test_degenerate_neighbourhoods_give_a_unit_normal():
    line = np.column_stack([np.arange(40.0), np.zeros(40), np.zeros(40)])
    same = np.zeros((40, 3))
    for xyz in (line, same):
        n = plane_normals(xyz, 8)
        assert np.all(np.isfinite(n))
        np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-9)
