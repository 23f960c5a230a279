"""The PatchMatch CPU kernel (numba): plane hypotheses per pixel, bilateral-weighted NCC,
red/black checkerboard propagation, random refinement, per-pixel view selection.

Conventions: a pixel (col, row) is the ray K^-1 (col, row, 1) (COLMAP's dense convention);
images are sampled with pixel index = position in every view, so the half-pixel offset of
image content cancels. Depth is camera z (mm); normals are unit, in the reference camera
frame, facing the camera.
"""
from __future__ import annotations

import numpy as np
from numba import njit, prange

INVALID_COST = 2.0
# a source joins the aggregated cost when it is within this of the best source's cost
VIEW_AGREEMENT = 0.25
# and keeps being evaluated at a pixel while it stays within this of the best
VIEW_KEEP = 0.6
# the cost kernels may fuse multiply-adds and divide by a shared reciprocal (the window corners' two
# coordinates): ~10 % of an NCC, results change in the last bits only. No reassociation, so sums keep
# their order and the results stay the same whatever the threads
FAST = {"contract", "arcp", "nsz"}


@njit(cache=True, inline="always")
def spread_step(h):
    """A step coprime to h near h / golden ratio: row = (i * step) % h visits every row once, and any
    contiguous run of i (prange gives each thread one) lands on rows spread evenly over the image,
    so the subject's rows (where all the work is) are shared evenly by any number of threads."""
    step = max(int(0.6180339887 * h), 1)
    while True:
        a, b = step, h
        while b:
            a, b = b, a % b
        if a == 1:
            return step
        step += 1


@njit(cache=True, inline="always")
def _hash(a: np.uint64) -> np.uint64:
    # splitmix64: a deterministic random stream per (pixel, iteration, slot), whatever the threads
    a = (a + np.uint64(0x9E3779B97F4A7C15))
    a = (a ^ (a >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    a = (a ^ (a >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return a ^ (a >> np.uint64(31))


@njit(cache=True, inline="always")
def _uniform(seed, row, col, it, slot) -> float:
    key = np.uint64(seed) * np.uint64(1000003) + np.uint64(row) * np.uint64(40009) + np.uint64(col)
    key = key * np.uint64(131) + np.uint64(it) * np.uint64(17) + np.uint64(slot)
    return (_hash(key) >> np.uint64(11)) * (1.0 / 9007199254740992.0)


@njit(cache=True, inline="always")
def _normal_towards(nx, ny, nz, rx, ry, rz):
    """Normalise (nx, ny, nz) and flip it to face the camera along the ray (rx, ry, rz)."""
    norm = np.sqrt(nx * nx + ny * ny + nz * nz) + 1e-12
    nx, ny, nz = nx / norm, ny / norm, nz / norm
    if nx * rx + ny * ry + nz * rz > 0:
        nx, ny, nz = -nx, -ny, -nz
    return nx, ny, nz


@njit(cache=True, parallel=True)
def reference_stats(ref, radius, step, sigma_color, sigma_spatial, min_std):
    """Per pixel: (3, H, W) sum of bilateral weights, weighted mean and std of the reference window;
    (H, W) active: the window's std is at least min_std (and it lies inside the image); and for the
    active pixels (H, W, 2K) NCC coefficients of its K window samples, interleaved (b_k, a_k):
    b_k = w_k / sum(w), a_k = b_k (r_k - mean) / std. With them a hypothesis' NCC is
    sum(a s) / std(s), std(s)^2 = sum(b s^2) - sum(b s)^2: everything that depends on the
    reference alone is computed once per pixel instead of for every hypothesis and source.
    Coefficients of inactive pixels are left unset (never read; their pages never touched), and their
    stats may be 0."""
    h, w = ref.shape
    n = (2 * radius) // step + 1
    stats = np.zeros((3, h, w), dtype=np.float32)
    active = np.zeros((h, w), dtype=np.bool_)
    coef = np.empty((h, w, 2 * n * n), dtype=np.float32)
    ic = 1.0 / (2 * sigma_color * sigma_color)
    isp = 1.0 / (2 * sigma_spatial * sigma_spatial)
    for row in prange(h):
        wgt = np.empty(n * n)
        for col in range(w):
            if row < radius or col < radius or row >= h - radius or col >= w - radius:
                continue
            # any weighted std of values spanning lo..hi is at most (hi - lo) / 2: windows that
            # flat (most of a dark background) are inactive without computing their weights
            lo = hi = ref[row, col]
            for dy in range(-radius, radius + 1, step):
                for dx in range(-radius, radius + 1, step):
                    r = ref[row + dy, col + dx]
                    lo, hi = min(lo, r), max(hi, r)
            if 0.5 * (hi - lo) < min_std:
                continue
            c = ref[row, col]
            sw = swr = swrr = 0.0
            k = 0
            for dy in range(-radius, radius + 1, step):
                for dx in range(-radius, radius + 1, step):
                    r = ref[row + dy, col + dx]
                    wk = np.exp(-(r - c) * (r - c) * ic - (dx * dx + dy * dy) * isp)
                    wgt[k] = wk
                    k += 1
                    sw += wk
                    swr += wk * r
                    swrr += wk * r * r
            mean = swr / sw
            std = np.sqrt(max(swrr / sw - mean * mean, 0.0))
            stats[0, row, col] = sw
            stats[1, row, col] = mean
            stats[2, row, col] = std
            if std < min_std or std <= 1e-5:
                continue
            active[row, col] = True
            inv_std = 1.0 / std
            k = 0
            for dy in range(-radius, radius + 1, step):
                for dx in range(-radius, radius + 1, step):
                    b = wgt[k] / sw
                    coef[row, col, 2 * k] = b
                    coef[row, col, 2 * k + 1] = b * (ref[row + dy, col + dx] - mean) * inv_std
                    k += 1
    return stats, coef, active


@njit(cache=True, inline="always")
def _corner(H, x, y, w, h):
    """(u, v, ok): the homography's image of (x, y); ok when it lies in front of the source camera and
    inside its bilinear domain."""
    z = H[2, 0] * x + H[2, 1] * y + H[2, 2]
    if z <= 0:
        return 0.0, 0.0, False
    u = (H[0, 0] * x + H[0, 1] * y + H[0, 2]) / z
    v = (H[1, 0] * x + H[1, 1] * y + H[1, 2]) / z
    return u, v, u >= 0 and v >= 0 and u <= w - 1.001 and v <= h - 1.001


@njit(cache=True, inline="always")
def _window_image(H, x0, y0, x1, y1, w, h, corners):
    """The images of the window's corners (x0, y0), (x1, y0), (x0, y1), (x1, y1) into corners (4, 2);
    False when one is behind the source camera or outside its image.

    A plane-induced homography with a positive denominator at the corners maps the (convex) window
    onto the convex quad of their images: with the corners inside the image every sample is, so the
    samples need no bounds checks. The samples are placed by interpolating the corners' images
    bilinearly instead of dividing by the homography's denominator at each: over a window that
    denominator changes by a few parts in 1e4 (more only for planes seen almost edge-on), which
    moves a sample by about 1e-5 px, far below what bilinear sampling resolves."""
    k = 0
    for y in (y0, y1):
        for x in (x0, x1):
            u, v, ok = _corner(H, x, y, w, h)
            if not ok:
                return False
            corners[k, 0], corners[k, 1] = u, v
            k += 1
    return True


@njit(cache=True, inline="always")
def _sample(src, u, v):
    """Bilinear sample of src at (u, v), inside the image (no checks)."""
    iu, iv = int(u), int(v)
    fu, fv = u - iu, v - iv
    top = src[iv, iu] + fu * (src[iv, iu + 1] - src[iv, iu])
    bot = src[iv + 1, iu] + fu * (src[iv + 1, iu + 1] - src[iv + 1, iu])
    return top + fv * (bot - top)


@njit(cache=True, inline="always")
def _ncc_cost(src, stats, coef, row, col, H, radius, step, corners):
    """1 - bilateral-weighted NCC between the reference window and its homography image in src
    (corners: a (4, 2) buffer)."""
    if stats[2, row, col] < 1e-5:
        return INVALID_COST
    h, w = src.shape
    n = (2 * radius) // step + 1
    last = -radius + step * (n - 1)  # the far corner's offset
    if not _window_image(H, col - radius, row - radius, col + last, row + last, w, h, corners):
        return INVALID_COST
    inv = 1.0 / (n - 1)
    lu, lv, ru, rv = corners[0, 0], corners[0, 1], corners[1, 0], corners[1, 1]
    dlu, dlv = (corners[2, 0] - lu) * inv, (corners[2, 1] - lv) * inv  # the left and right edges, per row
    dru, drv = (corners[3, 0] - ru) * inv, (corners[3, 1] - rv) * inv
    cf = coef[row, col]
    sb = sbb = sa = 0.0
    k = 0
    for _ in range(n):
        u, v = lu, lv
        du, dv = (ru - lu) * inv, (rv - lv) * inv
        for _ in range(n):
            s = _sample(src, u, v)
            b = cf[k]
            sb += b * s
            sbb += b * s * s
            sa += cf[k + 1] * s
            k += 2
            u += du
            v += dv
        lu += dlu
        lv += dlv
        ru += dru
        rv += drv
    var_s = sbb - sb * sb
    if var_s < 1e-10:
        return INVALID_COST
    ncc = sa / np.sqrt(var_s)
    return 1.0 - max(min(ncc, 1.0), -1.0)


@njit(cache=True)
def source_projections(Ks, Rs, ts, Kinv):
    """(S, 3, 4) [A | b] per source, A = K_s R_s K_ref^-1 and b = K_s t_s: the plane-induced homography
    is then H = A + b m^T with m = K_ref^-T n / dist, where m depends on the plane only, so one plane
    costs 9 multiply-adds per source instead of two 3x3 products."""
    n_src = Ks.shape[0]
    P = np.zeros((n_src, 3, 4))
    KR = np.zeros((3, 3))
    for s in range(n_src):
        for i in range(3):
            for j in range(3):
                KR[i, j] = Ks[s, i, 0] * Rs[s, 0, j] + Ks[s, i, 1] * Rs[s, 1, j] + Ks[s, i, 2] * Rs[s, 2, j]
        for i in range(3):
            for j in range(3):
                P[s, i, j] = KR[i, 0] * Kinv[0, j] + KR[i, 1] * Kinv[1, j] + KR[i, 2] * Kinv[2, j]
            P[s, i, 3] = Ks[s, i, 0] * ts[s, 0] + Ks[s, i, 1] * ts[s, 1] + Ks[s, i, 2] * ts[s, 2]
    return P


@njit(cache=True, inline="always")
def _plane_vector(Kinv, nx, ny, nz, dist, m):
    """m = K_ref^-T n / dist for the plane n . X = dist (reference camera frame)."""
    for j in range(3):
        m[j] = (nx * Kinv[0, j] + ny * Kinv[1, j] + nz * Kinv[2, j]) / dist


@njit(cache=True, inline="always")
def _homography(P, m, H):
    """H = K_src (R + t n^T / dist) K_ref^-1 = A + b m^T (see source_projections)."""
    for i in range(3):
        for j in range(3):
            H[i, j] = P[i, j] + P[i, 3] * m[j]


@njit(cache=True, inline="always")
def _project(R, t, K, x, y, z):
    """Pixel (u, v) and depth of point (x, y, z) moved by (R, t) into the camera with intrinsics K."""
    xs = R[0, 0] * x + R[0, 1] * y + R[0, 2] * z + t[0]
    ys = R[1, 0] * x + R[1, 1] * y + R[1, 2] * z + t[1]
    zs = R[2, 0] * x + R[2, 1] * y + R[2, 2] * z + t[2]
    if zs <= 0:
        return 0.0, 0.0, zs
    return (K[0, 0] * xs + K[0, 2] * zs) / zs, (K[1, 1] * ys + K[1, 2] * zs) / zs, zs


@njit(cache=True, inline="always")
def _geometric_error(col, row, depth, Kinv, K_src, R, t, src_depth, K_ref, R_inv, t_inv):
    """Forward-backward reprojection error (px) of the reference point through the source depth map."""
    x = depth * (Kinv[0, 0] * col + Kinv[0, 1] * row + Kinv[0, 2])
    y = depth * (Kinv[1, 0] * col + Kinv[1, 1] * row + Kinv[1, 2])
    u, v, zs = _project(R, t, K_src, x, y, depth)
    if zs <= 0:
        return 1e9
    iu, iv = int(np.floor(u + 0.5)), int(np.floor(v + 0.5))
    h, w = src_depth.shape
    if iu < 0 or iv < 0 or iu >= w or iv >= h:
        return 1e9
    ds = src_depth[iv, iu]
    if ds <= 0:
        return 1e9
    # back-project the source pixel with the source depth, into the reference image
    bx = ds * (iu - K_src[0, 2]) / K_src[0, 0]
    by = ds * (iv - K_src[1, 2]) / K_src[1, 1]
    pu, pv, rz = _project(R_inv, t_inv, K_ref, bx, by, ds)
    if rz <= 0:
        return 1e9
    return np.sqrt((pu - col) ** 2 + (pv - row) ** 2)


# inlined: as a call, passing its ~15 arrays (unpacked into ~150 words) cost more than the
# cheap part of the sweep around the NCCs; inlining cut a half-sweep's CPU time by about a quarter
@njit(cache=True, inline="always")
def _hypothesis_cost(ref, srcs, stats, coef, row, col, d, nx, ny, nz, K_ref, Kinv, Ks, Rs, ts, radius, step,
                     geom, src_depths, R_invs, t_invs, geom_weight, geom_max, per_view, H, use, P, m, corners):
    """Aggregated cost of plane (d, n) at (row, col); fills per_view with each source's cost."""
    rx = Kinv[0, 0] * col + Kinv[0, 1] * row + Kinv[0, 2]
    ry = Kinv[1, 0] * col + Kinv[1, 1] * row + Kinv[1, 2]
    dist = (nx * rx + ny * ry + nz) * d  # n . X with X = d (rx, ry, 1)
    if dist >= -1e-9:
        for s in range(srcs.shape[0]):
            per_view[s] = INVALID_COST
        return INVALID_COST
    n_src = srcs.shape[0]
    _plane_vector(Kinv, nx, ny, nz, dist, m)
    for s in range(n_src):
        if not use[s]:
            per_view[s] = INVALID_COST
            continue
        _homography(P[s], m, H)
        c = _ncc_cost(srcs[s], stats, coef, row, col, H, radius, step, corners)
        if geom and c < INVALID_COST:
            e = _geometric_error(col, row, d, Kinv, Ks[s], Rs[s], ts[s], src_depths[s], K_ref, R_invs[s], t_invs[s])
            c += geom_weight * min(e, geom_max)
        per_view[s] = c
    # view selection: the best source always counts; others only when they agree with it
    # (occluded or foreshortened views must not drag a good match down)
    best = INVALID_COST * 4
    for s in range(n_src):
        best = min(best, per_view[s])
    total = 0.0
    count = 0
    for s in range(n_src):
        if per_view[s] <= best + VIEW_AGREEMENT:
            total += per_view[s]
            count += 1
    return total / count


@njit(cache=True, inline="always")
def _keep_best(hyp, count, best, best_view, use, per_view, H, ref, srcs, stats, coef, row, col, K_ref, Kinv, Ks, Rs,
               ts, radius, step, geom, src_depths, R_invs, t_invs, geom_weight, geom_max, P, m, corners):
    """Evaluate hypotheses hyp[:count] = (d, nx, ny, nz); best = (cost, d, nx, ny, nz) is updated in place."""
    for k in range(count):
        c = _hypothesis_cost(ref, srcs, stats, coef, row, col, hyp[k, 0], hyp[k, 1], hyp[k, 2], hyp[k, 3], K_ref, Kinv,
                             Ks, Rs, ts, radius, step, geom, src_depths, R_invs, t_invs, geom_weight, geom_max, per_view,
                             H, use, P, m, corners)
        if c < best[0]:
            best[0] = c
            for j in range(4):
                best[j + 1] = hyp[k, j]
            for s in range(srcs.shape[0]):
                if use[s]:  # a skipped source keeps its last real cost
                    best_view[s] = per_view[s]


@njit(cache=True, inline="always")
def _same_plane(d, nx, ny, nz, d2, nx2, ny2, nz2):
    """The same normal and, along this pixel's ray, the same depth up to rounding."""
    return nx == nx2 and ny == ny2 and nz == nz2 and abs(d - d2) <= 1e-9 * d2


@njit(cache=True, parallel=True, fastmath=FAST)
def sweep(parity, it, seed, ref, srcs, stats, coef, active, depth, normal, cost, view_costs, K_ref, Kinv, Ks, Rs, ts,
          radius, step, depth_min, depth_max, perturb, geom, src_depths, R_invs, t_invs, geom_weight, geom_max):
    """One red or black half-sweep: propagate from neighbours, then refine randomly, in place.

    Returns the work done, for profiles: (propagation planes, refinement planes, propagation source
    evaluations, refinement source evaluations)."""
    h, w = ref.shape
    n_src = srcs.shape[0]
    work = np.zeros((h, 4), dtype=np.int64)  # per row, summed at the end (no cross-thread reduction)
    dirs = np.array([[-1, 0], [1, 0], [0, -1], [0, 1]])
    P = source_projections(Ks, Rs, ts, Kinv)
    spread = spread_step(h)
    for i in prange(h):
        row = (i * spread) % h
        H = np.empty((3, 3))
        m = np.empty(3)
        corners = np.empty((4, 2))
        per_view = np.empty(n_src)
        cand = np.empty((8, 2), dtype=np.int64)
        use = np.empty(n_src, dtype=np.bool_)
        best_view = np.empty(n_src)
        hyp = np.empty((8, 4))
        best = np.empty(5)
        n_prop = n_refine = ncc_prop = ncc_refine = 0
        start = (row + parity) % 2
        for col in range(start, w, 2):
            if not active[row, col]:
                continue
            # per-pixel view selection: sources far worse than the best one here (occluded, out of
            # view, too foreshortened) are skipped until the pixel's winner changes
            vbest = INVALID_COST
            for s in range(n_src):
                vbest = min(vbest, view_costs[s, row, col])
            n_use = 0
            for s in range(n_src):
                # early iterations explore with every source; later ones skip the hopeless
                use[s] = perturb >= 0.25 or view_costs[s, row, col] <= vbest + VIEW_KEEP
                best_view[s] = view_costs[s, row, col]
                if use[s]:
                    n_use += 1
            rx = Kinv[0, 0] * col + Kinv[0, 1] * row + Kinv[0, 2]
            ry = Kinv[1, 0] * col + Kinv[1, 1] * row + Kinv[1, 2]
            best[0], best[1] = cost[row, col], depth[row, col]
            best[2], best[3], best[4] = normal[0, row, col], normal[1, row, col], normal[2, row, col]
            # candidates of the other colour (ACMM): the 4 direct neighbours, and in each direction
            # the cheapest of the pixels 3, 5, ..., 11 away (reading costs is cheap, evaluating is not)
            nc = 0
            for k in range(4):
                cand[nc, 0], cand[nc, 1] = row + dirs[k, 0], col + dirs[k, 1]
                nc += 1
                far_cost, far_r, far_c = 1e9, -1, -1
                for dist in range(3, 13, 2):
                    r2, c2 = row + dirs[k, 0] * dist, col + dirs[k, 1] * dist
                    if 0 <= r2 < h and 0 <= c2 < w and active[r2, c2] and cost[r2, c2] < far_cost:
                        far_cost, far_r, far_c = cost[r2, c2], r2, c2
                cand[nc, 0], cand[nc, 1] = far_r, far_c
                nc += 1
            count = 0
            for k in range(nc):
                r2, c2 = cand[k, 0], cand[k, 1]
                if r2 < 0 or c2 < 0 or r2 >= h or c2 >= w or not active[r2, c2]:
                    continue
                # the neighbour's plane, intersected with this pixel's ray
                nx, ny, nz = normal[0, r2, c2], normal[1, r2, c2], normal[2, r2, c2]
                qx = Kinv[0, 0] * c2 + Kinv[0, 1] * r2 + Kinv[0, 2]
                qy = Kinv[1, 0] * c2 + Kinv[1, 1] * r2 + Kinv[1, 2]
                denom = nx * rx + ny * ry + nz
                if abs(denom) < 1e-9:
                    continue
                d = depth[r2, c2] * (nx * qx + ny * qy + nz) / denom
                if d < depth_min or d > depth_max:
                    continue
                # propagation copies planes, so neighbours often hold this pixel's plane or each
                # other's: a plane already scored here would score the same again
                if _same_plane(d, nx, ny, nz, best[1], best[2], best[3], best[4]):
                    continue
                seen = False
                for j in range(count):
                    if _same_plane(d, nx, ny, nz, hyp[j, 0], hyp[j, 1], hyp[j, 2], hyp[j, 3]):
                        seen = True
                        break
                if seen:
                    continue
                hyp[count, 0], hyp[count, 1], hyp[count, 2], hyp[count, 3] = d, nx, ny, nz
                count += 1
            _keep_best(hyp, count, best, best_view, use, per_view, H, ref, srcs, stats, coef, row, col, K_ref, Kinv, Ks,
                       Rs, ts, radius, step, geom, src_depths, R_invs, t_invs, geom_weight, geom_max, P, m, corners)
            n_prop += count
            ncc_prop += count * n_use
            # random refinement: a perturbed plane, a depth-only nudge, and a fresh random depth early on
            count = 0
            bd, bnx, bny, bnz = best[1], best[2], best[3], best[4]
            for slot in range(3):
                u1 = _uniform(seed, row, col, it * 2 + parity, slot * 4)
                u2 = _uniform(seed, row, col, it * 2 + parity, slot * 4 + 1)
                u3 = _uniform(seed, row, col, it * 2 + parity, slot * 4 + 2)
                u4 = _uniform(seed, row, col, it * 2 + parity, slot * 4 + 3)
                if slot == 0:
                    d = bd * (1 + perturb * 0.02 * (2 * u1 - 1))
                    nx, ny, nz = _normal_towards(bnx + perturb * (2 * u2 - 1), bny + perturb * (2 * u3 - 1),
                                                 bnz + perturb * (2 * u4 - 1), rx, ry, 1.0)
                elif slot == 1:
                    d = bd * (1 + perturb * 0.002 * (2 * u1 - 1))
                    nx, ny, nz = bnx, bny, bnz
                else:
                    if perturb < 0.25:
                        continue
                    d = depth_min + (depth_max - depth_min) * u1
                    nx, ny, nz = bnx, bny, bnz
                if d < depth_min or d > depth_max:
                    continue
                hyp[count, 0], hyp[count, 1], hyp[count, 2], hyp[count, 3] = d, nx, ny, nz
                count += 1
            _keep_best(hyp, count, best, best_view, use, per_view, H, ref, srcs, stats, coef, row, col, K_ref, Kinv, Ks,
                       Rs, ts, radius, step, geom, src_depths, R_invs, t_invs, geom_weight, geom_max, P, m, corners)
            n_refine += count
            ncc_refine += count * n_use
            for s in range(n_src):
                view_costs[s, row, col] = best_view[s]
            cost[row, col], depth[row, col] = best[0], best[1]
            normal[0, row, col], normal[1, row, col], normal[2, row, col] = best[2], best[3], best[4]
        work[row, 0], work[row, 1], work[row, 2], work[row, 3] = n_prop, n_refine, ncc_prop, ncc_refine
    total = work.sum(axis=0)
    return total[0], total[1], total[2], total[3]


@njit(cache=True, parallel=True)
def initialise(seed, ref_shape_h, ref_shape_w, active, Kinv, depth_min, depth_max, depth, normal):
    for row in prange(ref_shape_h):
        for col in range(ref_shape_w):
            if not active[row, col]:
                continue
            rx = Kinv[0, 0] * col + Kinv[0, 1] * row + Kinv[0, 2]
            ry = Kinv[1, 0] * col + Kinv[1, 1] * row + Kinv[1, 2]
            depth[row, col] = depth_min + (depth_max - depth_min) * _uniform(seed, row, col, 9999, 0)
            # a random normal within ~60 degrees of facing the camera
            nx = -rx + 1.2 * (2 * _uniform(seed, row, col, 9999, 1) - 1)
            ny = -ry + 1.2 * (2 * _uniform(seed, row, col, 9999, 2) - 1)
            nz = -1.0
            nx, ny, nz = _normal_towards(nx, ny, nz, rx, ry, 1.0)
            normal[0, row, col], normal[1, row, col], normal[2, row, col] = nx, ny, nz


@njit(cache=True, parallel=True, fastmath=FAST)
def evaluate_all(ref, srcs, stats, coef, active, depth, normal, K_ref, Kinv, Ks, Rs, ts, radius, step, geom,
                 src_depths, R_invs, t_invs, geom_weight, geom_max, cost, view_costs):
    """Cost of the current hypotheses at every active pixel, and each source's own cost."""
    h, w = ref.shape
    n_src = srcs.shape[0]
    P = source_projections(Ks, Rs, ts, Kinv)
    spread = spread_step(h)
    for i in prange(h):
        row = (i * spread) % h
        H = np.empty((3, 3))
        m = np.empty(3)
        corners = np.empty((4, 2))
        per_view = np.empty(n_src)
        use = np.ones(n_src, dtype=np.bool_)
        for col in range(w):
            if not active[row, col]:
                cost[row, col] = INVALID_COST
                for s in range(n_src):
                    view_costs[s, row, col] = INVALID_COST
                continue
            cost[row, col] = _hypothesis_cost(ref, srcs, stats, coef, row, col, depth[row, col], normal[0, row, col],
                                              normal[1, row, col], normal[2, row, col], K_ref, Kinv, Ks, Rs, ts, radius,
                                              step, geom, src_depths, R_invs, t_invs, geom_weight, geom_max, per_view, H,
                                              use, P, m, corners)
            for s in range(n_src):
                view_costs[s, row, col] = per_view[s]


@njit(cache=True, inline="always")
def _dense_weights(ref, row, col, radius, ic, isp, wbuf):
    """Bilateral weights of every pixel of the window into wbuf; (sum w, sum w r, sum w r^2)."""
    c = ref[row, col]
    sw = swr = swrr = 0.0
    k = 0
    for dy in range(-radius, radius + 1):
        for dx in range(-radius, radius + 1):
            r = ref[row + dy, col + dx]
            wgt = np.exp(-(r - c) * (r - c) * ic - (dx * dx + dy * dy) * isp)
            wbuf[k] = wgt
            k += 1
            sw += wgt
            swr += wgt * r
            swrr += wgt * r * r
    return sw, swr, swrr


@njit(cache=True, inline="always")
def _ncc_cost_dense(ref, src, row, col, H, radius, wbuf, sw, swr, swrr, corners):
    """1 - bilateral NCC over every pixel of the window (only when polishing: weights from _dense_weights;
    sample placement as in _ncc_cost)."""
    h, w = src.shape
    if not _window_image(H, col - radius, row - radius, col + radius, row + radius, w, h, corners):
        return INVALID_COST
    inv = 1.0 / (2 * radius)
    lu, lv, ru, rv = corners[0, 0], corners[0, 1], corners[1, 0], corners[1, 1]
    dlu, dlv = (corners[2, 0] - lu) * inv, (corners[2, 1] - lv) * inv
    dru, drv = (corners[3, 0] - ru) * inv, (corners[3, 1] - rv) * inv
    sws = swss = swrs = 0.0
    k = 0
    for dy in range(-radius, radius + 1):
        y = row + dy
        u, v = lu, lv
        du, dv = (ru - lu) * inv, (rv - lv) * inv
        for dx in range(-radius, radius + 1):
            s = _sample(src, u, v)
            wgt = wbuf[k]
            k += 1
            sws += wgt * s
            swss += wgt * s * s
            swrs += wgt * ref[y, col + dx] * s
            u += du
            v += dv
        lu += dlu
        lv += dlv
        ru += dru
        rv += drv
    mean_r, mean_s = swr / sw, sws / sw
    var_r, var_s = swrr / sw - mean_r * mean_r, swss / sw - mean_s * mean_s
    if var_s < 1e-10 or var_r < 1e-10:
        return INVALID_COST
    ncc = (swrs / sw - mean_r * mean_s) / np.sqrt(var_r * var_s)
    return 1.0 - max(min(ncc, 1.0), -1.0)


@njit(cache=True, parallel=True, fastmath=FAST)
def polish(ref, srcs, active, depth, normal, view_costs, K_ref, Kinv, Ks, Rs, ts, radius, sigma_color, sigma_spatial,
           rel_step):
    """Sub-step depth: the winning plane at depths d (1 + k rel_step), k = -1, 0, 1, scored with the dense
    window and the sources that agreed with the winner; a parabola through them gives the depth (a
    minimum at an end moves the depth one step that way)."""
    h, w = ref.shape
    n_src = srcs.shape[0]
    ic = 1.0 / (2 * sigma_color * sigma_color)
    isp = 1.0 / (2 * sigma_spatial * sigma_spatial)
    P = source_projections(Ks, Rs, ts, Kinv)
    spread = spread_step(h)
    for i in prange(h):
        row = (i * spread) % h
        if row < radius or row >= h - radius:
            continue
        H = np.empty((3, 3))
        m = np.empty(3)
        corners = np.empty((4, 2))
        costs = np.empty(3)
        wbuf = np.empty((2 * radius + 1) ** 2)
        for col in range(radius, w - radius):
            d0 = depth[row, col]
            if not active[row, col] or d0 <= 0:
                continue
            nx, ny, nz = normal[0, row, col], normal[1, row, col], normal[2, row, col]
            rx = Kinv[0, 0] * col + Kinv[0, 1] * row + Kinv[0, 2]
            ry = Kinv[1, 0] * col + Kinv[1, 1] * row + Kinv[1, 2]
            vbest = INVALID_COST
            for s in range(n_src):
                vbest = min(vbest, view_costs[s, row, col])
            # the reference window's weights are the same for the three depths and every source
            sw, swr, swrr = _dense_weights(ref, row, col, radius, ic, isp, wbuf)
            for k in range(3):
                d = d0 * (1 + (k - 1) * rel_step)
                dist = (nx * rx + ny * ry + nz) * d
                total = 0.0
                count = 0
                if dist < -1e-9:
                    _plane_vector(Kinv, nx, ny, nz, dist, m)
                    for s in range(n_src):
                        if view_costs[s, row, col] > vbest + VIEW_AGREEMENT:
                            continue
                        _homography(P[s], m, H)
                        total += _ncc_cost_dense(ref, srcs[s], row, col, H, radius, wbuf, sw, swr, swrr, corners)
                        count += 1
                costs[k] = total / count if count else INVALID_COST
            a, b, c = costs[0], costs[1], costs[2]
            if b > a or b > c:
                depth[row, col] = d0 * (1 + (-1 if a < c else 1) * rel_step)
                continue
            curv = a - 2 * b + c
            offset = 0.5 * (a - c) / curv if curv > 1e-12 else 0.0
            depth[row, col] = d0 * (1 + offset * rel_step)


@njit(cache=True, inline="always")
def _triangulates(x, y, d, centre, cos_max):
    """The rays from the reference and from the camera at ``centre`` (reference frame) meet at the
    surface point (x, y, d) at an angle whose cosine is at most cos_max."""
    na = np.sqrt(x * x + y * y + d * d) + 1e-12
    bx, by, bz = centre[0] - x, centre[1] - y, centre[2] - d
    nb = np.sqrt(bx * bx + by * by + bz * bz) + 1e-12
    return (-x * bx - y * by - d * bz) / (na * nb) <= cos_max


@njit(cache=True, parallel=True)
def consistent(srcs, stats, coef, active, depth, normal, K_ref, Kinv, Ks, Rs, ts, radius, step, min_ncc, centres,
               cos_max, geom, src_depths, R_invs, t_invs, geom_max, min_num, keep):
    """keep[row, col]: an active pixel with a depth that at least min_num sources confirm: NCC of its plane
    at least min_ncc, a triangulation angle above the minimum and, with ``geom``, a forward-backward
    reprojection error through the source's depth map of at most geom_max px. The cheap geometric
    tests run first and a pixel stops at its min_num-th confirming source, so most pixels cost one
    NCC instead of one per source."""
    h, w = depth.shape
    n_src = srcs.shape[0]
    P = source_projections(Ks, Rs, ts, Kinv)
    spread = spread_step(h)
    for i in prange(h):
        row = (i * spread) % h
        H = np.empty((3, 3))
        m = np.empty(3)
        corners = np.empty((4, 2))
        for col in range(w):
            d = depth[row, col]
            if not active[row, col]:
                keep[row, col] = False
                continue
            count = 0
            if d > 0 and min_num > 0:
                rx = Kinv[0, 0] * col + Kinv[0, 1] * row + Kinv[0, 2]
                ry = Kinv[1, 0] * col + Kinv[1, 1] * row + Kinv[1, 2]
                nx, ny, nz = normal[0, row, col], normal[1, row, col], normal[2, row, col]
                dist = (nx * rx + ny * ry + nz) * d
                if dist < -1e-9:
                    _plane_vector(Kinv, nx, ny, nz, dist, m)
                for s in range(n_src):
                    if not _triangulates(d * rx, d * ry, d, centres[s], cos_max):
                        continue
                    if geom and _geometric_error(col, row, d, Kinv, Ks[s], Rs[s], ts[s], src_depths[s], K_ref, R_invs[s],
                                                 t_invs[s]) > geom_max:
                        continue
                    c = INVALID_COST
                    if dist < -1e-9:
                        _homography(P[s], m, H)
                        c = _ncc_cost(srcs[s], stats, coef, row, col, H, radius, step, corners)
                    if 1.0 - c >= min_ncc:
                        count += 1
                        if count >= min_num:
                            break
            keep[row, col] = count >= min_num


@njit(cache=True, parallel=True)
def upsample_planes(coarse_depth, coarse_normal, Kc_inv, scale, Kinv, active, depth, normal):
    """Start a finer level from a coarser one: each pixel takes the plane of the coarse pixel at its
    position (pixel index = image position in both, so positions scale by ``scale``) and intersects it
    with its own ray."""
    h, w = depth.shape
    hc, wc = coarse_depth.shape
    for row in prange(h):
        for col in range(w):
            if not active[row, col]:
                continue
            cr = min(max(int(row * scale + 0.5), 0), hc - 1)
            cc = min(max(int(col * scale + 0.5), 0), wc - 1)
            d = coarse_depth[cr, cc]
            if d <= 0:
                continue
            nx, ny, nz = coarse_normal[0, cr, cc], coarse_normal[1, cr, cc], coarse_normal[2, cr, cc]
            qx = Kc_inv[0, 0] * cc + Kc_inv[0, 1] * cr + Kc_inv[0, 2]
            qy = Kc_inv[1, 0] * cc + Kc_inv[1, 1] * cr + Kc_inv[1, 2]
            rx = Kinv[0, 0] * col + Kinv[0, 1] * row + Kinv[0, 2]
            ry = Kinv[1, 0] * col + Kinv[1, 1] * row + Kinv[1, 2]
            denom = nx * rx + ny * ry + nz
            if abs(denom) < 1e-9:
                continue
            depth[row, col] = d * (nx * qx + ny * qy + nz) / denom
            normal[0, row, col], normal[1, row, col], normal[2, row, col] = nx, ny, nz
