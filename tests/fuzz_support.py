"""Parser fuzzing shared by tests/test_fuzz.py (bounded, in CI) and benchmarks/bench_fuzz.py (longer).

A target is a real file the project reads (a calibration, rig.toml, a COLMAP model, a depth map,
workspace.json, manifest.json, a PLY) and the function that reads it. Hypothesis mutates the file's
bytes (truncation, byte flips, huge counts, NaN/inf and wrong-typed tokens, dropped or repeated
lines, JSON fields removed or retyped) and each case must end one of two ways: the reader returns,
or it raises the project's own error whose message is one line naming the file. Either way the
folder is unchanged and nothing new appears in it. Anything else (another exception, a message
naming no file, a written file) is a finding.
"""
from __future__ import annotations

import faulthandler
import hashlib
import json
import re
import shutil
import struct
import traceback
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from hypothesis import HealthCheck, given, settings
from hypothesis import seed as fixed_seed
from hypothesis import strategies as st

from blender_addon.errors import AddonError
from colmap_bridge.errors import BridgeError

ERRORS = (BridgeError, AddonError)
NUMBER = re.compile(rb"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?")
BAD_TOKENS = [b"nan", b"inf", b"-inf", b"1e400", b"-1", b"0", b"99999999999999999999999", b"abc", b"", b"1.5",
              b"0x10", b"[]", b'"x"', b"true"]
BAD_JSON = [None, "x", -1, 0, 1e308, float("nan"), float("inf"), [], {}, True, 2**70, [1, 2], {"a": 1}, ""]
HUGE = [2**31 - 1, 2**32 - 1, 2**63 - 1, 2**64 - 1, 2**40, 10**9]
# a reader still busy after this long is a hang (pycolmap loops past a file's end on a bad count):
# the process stops with every thread's traceback, the reader's among them, rather than never ending
CASE_TIMEOUT_S = 60


@dataclass(frozen=True)
class Target:
    name: str
    file: Path  # the real file to mutate (in a folder the harness copies per case)
    read: Callable[[Path], object]  # reads the file (or its folder)
    kind: str = "text"  # text | binary | json | ply


@dataclass
class Findings:
    cases: int = 0
    by_kind: dict[str, int] = field(default_factory=dict)
    rejected: int = 0  # cases that ended in a clear error (the rest were read as valid)
    found: list[dict] = field(default_factory=list)


def tree_state(root: Path) -> str:
    h = hashlib.sha256()
    for p in sorted(root.rglob("*")):
        h.update(str(p.relative_to(root)).encode())
        if p.is_file():
            h.update(p.read_bytes())
    return h.hexdigest()


def _line_spans(data: bytes) -> list[tuple[int, int]]:
    spans, pos = [], 0
    for line in data.splitlines(keepends=True):
        spans.append((pos, pos + len(line)))
        pos += len(line)
    return spans


@st.composite
def mutation(draw, data: bytes, kind: str):
    """(description, mutated bytes)."""
    kinds = ["truncate", "flip", "insert"]
    if kind in ("text", "ply"):
        kinds += ["token", "drop-line", "repeat-line"]
    if kind in ("binary", "ply", "map"):
        kinds += ["huge-count"]
    if kind == "map":  # the W&H&C& header is text
        kinds += ["token", "token"]
    if kind == "json":
        kinds += ["json-drop", "json-retype", "json-drop", "json-retype"]
    how = draw(st.sampled_from(kinds))
    limit = len(data)
    if kind == "ply":  # the header is where a reader can go wrong; the body is bytes it copies
        limit = min(len(data), data.find(b"end_header") + 16 if b"end_header" in data else len(data))
    if kind == "map":  # likewise a depth map's "W&H&C&" header, and the first values after it
        limit = min(len(data), _nth(data, b"&", 3) + 9)
    if how == "truncate":
        cut = draw(st.integers(0, max(len(data) - 1, 0)))
        return f"truncate at {cut}", data[:cut]
    if how == "flip":
        out = bytearray(data)
        spots = draw(st.lists(st.tuples(st.integers(0, max(limit - 1, 0)), st.integers(1, 255)), min_size=1,
                              max_size=4))
        for i, x in spots:
            out[i] ^= x
        return f"flip {spots}", bytes(out)
    if how == "insert":
        at = draw(st.integers(0, limit))
        junk = draw(st.binary(min_size=1, max_size=16))
        return f"insert {junk!r} at {at}", data[:at] + junk + data[at:]
    if how == "huge-count":
        # half the time in the first records, where a file's counts (and its first nested ones) are
        at = draw(st.one_of(st.integers(0, max(min(limit, 256) - 8, 0)), st.integers(0, max(limit - 8, 0))))
        value = draw(st.sampled_from(HUGE))
        width = draw(st.sampled_from([4, 8]))
        packed = struct.pack("<Q", value % 2**64)[:width]
        if kind in ("ply", "map"):  # counts are ASCII in a PLY or map header
            numbers = list(NUMBER.finditer(data[:limit]))
            if not numbers:
                return "no number", data
            m = numbers[draw(st.integers(0, len(numbers) - 1))]
            return f"count {value} at {m.start()}", data[:m.start()] + str(value).encode() + data[m.end():]
        return f"u{width * 8} {value} at {at}", data[:at] + packed + data[at + width:]
    if how == "token":
        numbers = list(NUMBER.finditer(data[:limit]))
        if not numbers:
            return "no number", data
        m = numbers[draw(st.integers(0, len(numbers) - 1))]
        token = draw(st.sampled_from(BAD_TOKENS))
        return f"token {m.group()!r}->{token!r} at {m.start()}", data[:m.start()] + token + data[m.end():]
    if how in ("drop-line", "repeat-line"):
        spans = [s for s in _line_spans(data) if s[0] < limit]
        if not spans:
            return "no line", data
        a, b = spans[draw(st.integers(0, len(spans) - 1))]
        line = data[a:b]
        return (f"{how} {line[:40]!r}", data[:a] + data[b:] if how == "drop-line" else data[:b] + line + data[b:])
    # JSON: a random field of the parsed document removed or given another type
    doc = json.loads(data)
    paths = list(_json_paths(doc))
    if not paths:
        return "no field", data
    path = paths[draw(st.integers(0, len(paths) - 1))]
    parent = doc
    for key in path[:-1]:
        parent = parent[key]
    if how == "json-drop":
        del parent[path[-1]]
        desc = f"drop {'/'.join(map(str, path))}"
    else:
        value = draw(st.sampled_from(BAD_JSON))
        parent[path[-1]] = value
        desc = f"set {'/'.join(map(str, path))} = {value!r}"
    return desc, json.dumps(doc).encode()


def _nth(data: bytes, byte: bytes, n: int) -> int:
    pos = -1
    for _ in range(n):
        pos = data.find(byte, pos + 1)
        if pos < 0:
            return len(data)
    return pos


def _json_paths(doc, prefix=()):
    items = doc.items() if isinstance(doc, dict) else enumerate(doc) if isinstance(doc, list) else ()
    for key, value in items:
        yield prefix + (key,)
        yield from _json_paths(value, prefix + (key,))


def run_case(target: Target, work: Path, description: str, data: bytes) -> tuple[str, dict | None]:
    """One mutated file through its reader: ("read" or "refused", None) if it behaved, else
    ("finding", what went wrong)."""
    if work.exists():
        shutil.rmtree(work)
    shutil.copytree(target.file.parent, work)
    path = work / target.file.name
    path.write_bytes(data)
    before = tree_state(work)
    problem, outcome = None, "read"
    faulthandler.dump_traceback_later(CASE_TIMEOUT_S, exit=True)
    try:
        target.read(path)
    except ERRORS as e:
        outcome = "refused"
        text = str(e)
        if "\n" in text:
            problem = f"message of {text.count(chr(10)) + 1} lines: {text!r}"
        elif path.name not in text and path.parent.name not in text:
            problem = f"message names no file: {text!r}"
    except Exception as e:  # noqa: BLE001 - any other exception is the finding
        where = traceback.extract_tb(e.__traceback__)[-1]
        problem = f"{type(e).__name__}: {e} (at {Path(where.filename).name}:{where.lineno})"
    finally:
        faulthandler.cancel_dump_traceback_later()
    if problem is None and tree_state(work) != before:
        problem = "the reader changed its folder"
    if problem is None:
        return outcome, None
    return "finding", {"target": target.name, "mutation": description, "problem": " ".join(problem.split())[:300]}


def fuzz(target: Target, work_root: Path, *, max_examples: int, seed: int = 15) -> Findings:
    """Run ``max_examples`` mutations of ``target`` (reproducible: derandomized from ``seed``)."""
    original = target.file.read_bytes()
    result = Findings()
    work = work_root / f"fuzz-{target.name}"

    @fixed_seed(seed)
    @settings(max_examples=max_examples, database=None, deadline=None, print_blob=False,
              suppress_health_check=list(HealthCheck))
    @given(case=mutation(original, target.kind))
    def one(case):
        description, data = case
        result.cases += 1
        how = description.split()[0]
        result.by_kind[how] = result.by_kind.get(how, 0) + 1
        outcome, found = run_case(target, work, description, data)
        result.rejected += outcome == "refused"
        if found is not None and all(f["problem"] != found["problem"] for f in result.found):
            result.found.append(found)

    one()
    shutil.rmtree(work, ignore_errors=True)
    return result


def build_targets(root: Path, capture: Path, workspace: Path, data: Path) -> list[Target]:
    """The real files, each in its own folder under ``root``: the synthetic capture's .tka and rig.toml,
    Willson's Tsai file and dinoSparseRing's K/R/t file (``data`` = tests/data), the imported workspace's
    model (binary and as text), workspace.json, a depth map, an output manifest and PLY files as the
    bridge writes them."""
    import numpy as np
    import pycolmap

    from blender_addon.io.manifest import read_manifest
    from blender_addon.io.ply import read_points
    from blender_addon.io.ply_mesh import read_ply_mesh
    from colmap_bridge.calibration import read_calibration
    from colmap_bridge.contract import manifest
    from colmap_bridge.contract.workspace_meta import read_workspace_meta
    from colmap_bridge.meshio import read_mesh, read_ply, write_ply
    from colmap_bridge.rig import load_capture, read_rig, write_rig
    from colmap_bridge.workspace.dense import read_sparse_model
    from colmap_bridge.workspace.maps import read_map, write_map
    from blender_addon.io.colmap_model import read_views

    def bridge_model(p: Path):
        """As the bridge reads a model: pycolmap's, then the names and parameters of what it holds."""
        rec = read_sparse_model(p.parent)
        return [im.name for im in rec.images.values()], [list(c.params) for c in rec.cameras.values()]

    def place(name: str, src: Path, as_name: str | None = None) -> Path:
        (root / name).mkdir(parents=True, exist_ok=True)
        return Path(shutil.copy(src, root / name / (as_name or src.name)))

    rig = load_capture(capture).rig
    write_rig(root / "rig" / "rig.toml", rig)
    for f in ("cameras", "images", "points3D", "rigs", "frames"):
        if (workspace / "sparse" / f"{f}.bin").is_file():
            place("model_bin", workspace / "sparse" / f"{f}.bin")
    (root / "model_txt").mkdir()
    pycolmap.Reconstruction(str(workspace / "sparse")).write_text(str(root / "model_txt"))
    place("workspace_meta", workspace / "workspace.json")
    rng = np.random.default_rng(15)
    (root / "maps").mkdir()
    write_map(root / "maps" / "STEREO_1A_000.png.geometric.bin", rng.uniform(400, 600, (12, 10)).astype(np.float32))
    write_map(root / "maps" / "STEREO_1A_000.png.normal.bin", rng.normal(size=(12, 10, 3)).astype(np.float32))
    out = root / "out"
    (out / "frame_000" / "workspace").mkdir(parents=True)
    pts = rng.normal(size=(40, 3)) * 50
    colours = {c: rng.integers(0, 255, 40).astype(np.uint8) for c in ("red", "green", "blue")}
    write_ply(out / "frame_000" / "fused.ply", pts, vertex_props=colours)
    faces = np.array([[i, (i + 1) % 40, (i + 7) % 40] for i in range(40)])
    write_ply(out / "frame_000" / "mesh.ply", pts, faces)
    (out / "frame_000" / "report.json").write_text("{}\n")
    entry = manifest.frame_entry(out, "000", workspace=out / "frame_000" / "workspace",
                                 fused=out / "frame_000" / "fused.ply", mesh=out / "frame_000" / "mesh.ply",
                                 report=out / "frame_000" / "report.json", quality={"fused_points": 40})
    manifest.write_manifest(out, up=[0, -1, 0], roles={c: rig.roles[c].value for c in rig.names},
                            pairs=[(p.reference, p.source) for p in rig.pairs], frames={"000": entry},
                            matchers=("patchmatch",), capture=capture, bridge_version="0")
    (root / "ply_ascii").mkdir()
    (root / "ply_ascii" / "mesh.ply").write_text(
        "ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\nproperty float z\n"
        "element face 2\nproperty list uchar int vertex_indices\nend_header\n"
        "0 0 0\n1 0 0\n0 1 0\n0 0 1\n3 0 1 2\n3 0 2 3\n")

    tsai = place("tsai", data / "tsai-willson" / "ncc_cpcc.dat")
    return [
        Target("tsai", tsai, lambda p: read_calibration(p, fmt="tsai")),
        Target("tka", place("tka", capture / "calib" / "calib_1A.tka"), read_calibration),
        Target("krt", place("krt", data / "middlebury" / "dinoSparseRing" / "dinoSR_par.txt"), read_calibration),
        Target("rig.toml", root / "rig" / "rig.toml", read_rig),
        Target("cameras.bin", root / "model_bin" / "cameras.bin", lambda p: read_views(p.parent), "binary"),
        Target("images.bin", root / "model_bin" / "images.bin", lambda p: read_views(p.parent), "binary"),
        Target("cameras.txt", root / "model_txt" / "cameras.txt", lambda p: read_views(p.parent)),
        Target("images.txt", root / "model_txt" / "images.txt", lambda p: read_views(p.parent)),
        Target("cameras.txt (bridge)", root / "model_txt" / "cameras.txt", bridge_model),
        Target("images.txt (bridge)", root / "model_txt" / "images.txt", bridge_model),
        # the whole reads, checks then pycolmap: what passes the checks must not hang or crash pycolmap
        Target("points3D.bin (add-on)", root / "model_bin" / "points3D.bin", lambda p: read_views(p.parent), "binary"),
        Target("cameras.bin (bridge)", root / "model_bin" / "cameras.bin", bridge_model,
               "binary"),
        Target("images.bin (bridge)", root / "model_bin" / "images.bin", bridge_model,
               "binary"),
        Target("points3D.bin (bridge)", root / "model_bin" / "points3D.bin", bridge_model,
               "binary"),
        Target("depth map", root / "maps" / "STEREO_1A_000.png.geometric.bin", read_map, "binary"),
        Target("depth map header", root / "maps" / "STEREO_1A_000.png.geometric.bin", read_map, "map"),
        Target("normal map", root / "maps" / "STEREO_1A_000.png.normal.bin", read_map, "binary"),
        Target("workspace.json", root / "workspace_meta" / "workspace.json", lambda p: read_workspace_meta(p.parent),
               "json"),
        Target("manifest.json", out / "manifest.json", read_manifest, "json"),
        Target("fused.ply (add-on)", out / "frame_000" / "fused.ply", read_points, "ply"),
        Target("fused.ply (bridge)", out / "frame_000" / "fused.ply", read_ply, "ply"),
        Target("mesh.ply (add-on)", out / "frame_000" / "mesh.ply", read_ply_mesh, "ply"),
        Target("mesh.ply (bridge)", out / "frame_000" / "mesh.ply", read_mesh, "ply"),
        Target("ascii mesh.ply (add-on)", root / "ply_ascii" / "mesh.ply", read_ply_mesh, "ply"),
    ]
