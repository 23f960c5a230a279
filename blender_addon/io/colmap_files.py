"""Structural checks of a COLMAP model folder before pycolmap reads it.

pycolmap's readers answer a truncated or inconsistent file with messages such as
"unordered_map::at" or std::bad_alloc, and can allocate gigabytes on garbage counts. These checks
walk the small files (cameras, images, rigs, frames) completely and the points file by its header,
so a broken model is reported by file, entry and field before anything is read for real.

Binary layouts (little endian, COLMAP 3.x and 4.x; rigs and frames exist from COLMAP 3.12 on):
  cameras.bin   u64 n; n x (i32 id, i32 model, u64 width, u64 height, f64 params[model])
  images.bin    u64 n; n x (u32 id, f64 qw qx qy qz tx ty tz, u32 camera_id, name NUL, u64 m, m x 24 bytes)
  rigs.bin      u64 n; n x (u32 id, u32 k, [i32 type, u32 id] ref if k, (k-1) x (i32, u32, u8 has_pose, [7 f64]))
  frames.bin    u64 n; n x (u32 id, u32 rig_id, 7 f64, u32 k, k x (i32 type, u32 sensor_id, u64 data_id))
  points3D.bin  u64 n; n x (u64 id, 3 f64, 3 u8, f64 error, u64 t, t x 8 bytes)
"""
from __future__ import annotations

import math
import struct
from dataclasses import dataclass, field
from pathlib import Path

from ..errors import ReconstructionError

# Parameter counts of COLMAP's camera models, by id and by name (colmap/sensor/models.h).
CAMERA_MODELS = {
    0: ("SIMPLE_PINHOLE", 3), 1: ("PINHOLE", 4), 2: ("SIMPLE_RADIAL", 4), 3: ("RADIAL", 5),
    4: ("OPENCV", 8), 5: ("OPENCV_FISHEYE", 8), 6: ("FULL_OPENCV", 12), 7: ("FOV", 5),
    8: ("SIMPLE_RADIAL_FISHEYE", 4), 9: ("RADIAL_FISHEYE", 5), 10: ("THIN_PRISM_FISHEYE", 12),
    11: ("RAD_TAN_THIN_PRISM_FISHEYE", 16),
}
PARAMS_BY_NAME = {name: count for name, count in CAMERA_MODELS.values()}
MODEL_FILES = ("cameras", "images", "points3D")
OPTIONAL_FILES = ("rigs", "frames")
MIN_POINT_BYTES = 8 + 24 + 3 + 8 + 8


@dataclass
class ModelSummary:
    """What the structural check learned: the format, and ids for cross-checks."""

    folder: Path
    kind: str  # "bin" or "txt"
    camera_ids: set[int] = field(default_factory=set)
    image_camera_ids: dict[int, int] = field(default_factory=dict)  # image id -> camera id
    image_names: dict[int, str] = field(default_factory=dict)
    has_rigs: bool = False


def find_model_kind(folder: Path) -> str | None:
    """'bin' or 'txt' when the folder holds a COLMAP model (cameras, images, points3D), else None."""
    for kind in ("bin", "txt"):
        if (folder / f"cameras.{kind}").is_file():
            return kind
    return None


def check_model(folder: str | Path) -> ModelSummary:
    """Check every file of the model in `folder`; raise ReconstructionError naming the first fault."""
    folder = Path(folder)
    kind = find_model_kind(folder) or next((k for k in ("bin", "txt") for n in MODEL_FILES
                                            if (folder / f"{n}.{k}").is_file()), None)
    if kind is None:
        raise ReconstructionError(folder, "no COLMAP model here: expected cameras.bin/images.bin/points3D.bin "
                                          "or cameras.txt/images.txt/points3D.txt")
    for name in MODEL_FILES:
        if not (folder / f"{name}.{kind}").is_file():
            raise ReconstructionError(folder / f"{name}.{kind}", "missing: expected "
                                      + ", ".join(f"{n}.{kind}" for n in MODEL_FILES) + " (a COLMAP model)")
    rigs, frames = (folder / f"rigs.{kind}").is_file(), (folder / f"frames.{kind}").is_file()
    if rigs != frames:
        have, lack = ("rigs", "frames") if rigs else ("frames", "rigs")
        raise ReconstructionError(folder / f"{lack}.{kind}", f"missing: expected it beside {have}.{kind} "
                                  "(COLMAP reads rigs and frames only as a pair)")
    summary = ModelSummary(folder=folder, kind=kind, has_rigs=rigs)
    if kind == "bin":
        _check_binary(summary)
    else:
        _check_text(summary)
    for image_id, camera_id in summary.image_camera_ids.items():
        if camera_id not in summary.camera_ids:
            raise ReconstructionError(folder / f"images.{kind}",
                                      f"image {image_id} ({summary.image_names[image_id]}) refers to camera "
                                      f"{camera_id}, expected one of the cameras in cameras.{kind} "
                                      f"({sorted(summary.camera_ids)})")
    return summary


class _Reader:
    """Sequential little-endian reads over one file's bytes with errors that name the file and entry."""

    def __init__(self, path: Path):
        self.path = path
        self.data = path.read_bytes()
        self.pos = 0

    def take(self, fmt: str, what: str):
        size = struct.calcsize("<" + fmt)
        if self.pos + size > len(self.data):
            raise ReconstructionError(self.path, f"truncated: file ends at byte {len(self.data)} inside {what} "
                                      f"(expected {size} more bytes at byte {self.pos})")
        values = struct.unpack_from("<" + fmt, self.data, self.pos)
        self.pos += size
        return values

    def skip(self, size: int, what: str) -> None:
        if self.pos + size > len(self.data):
            raise ReconstructionError(self.path, f"truncated: file ends at byte {len(self.data)} inside {what} "
                                      f"(expected {size} bytes at byte {self.pos})")
        self.pos += size

    def name(self, what: str) -> str:
        end = self.data.find(b"\0", self.pos)
        if end < 0:
            raise ReconstructionError(self.path, f"truncated: {what} has no terminating NUL byte")
        try:  # pycolmap hands names to Python as UTF-8 and fails on anything else
            text = self.data[self.pos:end].decode("utf-8")
        except UnicodeDecodeError as e:
            raise ReconstructionError(self.path, f"{what} is not UTF-8 text (byte {self.pos + e.start}: "
                                      f"{self.data[self.pos:end][:40]!r})") from None
        self.pos = end + 1
        return text

    def count(self, what: str, min_entry_bytes: int) -> int:
        (n,) = self.take("Q", f"the number of {what}")
        if n * min_entry_bytes > len(self.data) - self.pos:
            raise ReconstructionError(self.path, f"truncated or corrupt: the header says {n} {what}, expected at "
                                      f"least {n * min_entry_bytes} more bytes, the file has "
                                      f"{len(self.data) - self.pos}")
        return n

    def finish(self) -> None:
        if self.pos != len(self.data):
            raise ReconstructionError(self.path, f"corrupt: expected the file to end after the last entry (byte "
                                      f"{self.pos}), found {len(self.data) - self.pos} more bytes")


def _finite(values, path: Path, what: str) -> None:
    if not all(math.isfinite(v) for v in values):
        raise ReconstructionError(path, f"{what}: expected finite numbers, got {list(values)}")


def _check_binary(summary: ModelSummary) -> None:
    folder = summary.folder
    r = _Reader(folder / "cameras.bin")
    for i in range(r.count("cameras", 24)):
        camera_id, model, width, height = r.take("iiQQ", f"camera #{i}")
        if model not in CAMERA_MODELS:
            raise ReconstructionError(r.path, f"camera {camera_id}: model id {model}, expected one of "
                                      f"{sorted(CAMERA_MODELS)}")
        params = r.take("d" * CAMERA_MODELS[model][1], f"camera {camera_id}'s parameters")
        _finite(params, r.path, f"camera {camera_id} parameters")
        if width <= 0 or height <= 0 or camera_id in summary.camera_ids:
            raise ReconstructionError(r.path, f"camera {camera_id}: expected a unique id and a positive size, got "
                                      f"{width}x{height}")
        summary.camera_ids.add(camera_id)
    r.finish()

    r = _Reader(folder / "images.bin")
    for i in range(r.count("images", 4 + 56 + 4 + 1 + 8)):
        (image_id,) = r.take("I", f"image #{i}")
        pose = r.take("7d", f"image {image_id}'s pose")
        _finite(pose, r.path, f"image {image_id} pose")
        (camera_id,) = r.take("I", f"image {image_id}'s camera id")
        name = r.name(f"image {image_id}'s name")
        (num_points,) = r.take("Q", f"image {image_id}'s number of 2D points")
        r.skip(24 * num_points, f"image {image_id}'s {num_points} 2D points")
        summary.image_camera_ids[image_id] = camera_id
        summary.image_names[image_id] = name
    r.finish()

    if summary.has_rigs:
        _check_rigs_frames_binary(summary)

    _check_points_binary(folder / "points3D.bin")


def _check_points_binary(path: Path) -> None:
    """Walk the points' track lengths to the file's end. pycolmap reads a track entry by entry
    and, past the end of the file, keeps going: one flipped byte in a track length (or a shifted
    record whose next "length" is other bytes) holds Blender for hours. The walk reads one
    number per point (about a second for a million points)."""
    r = _Reader(path)
    length = struct.Struct("<Q")
    data, end = r.data, len(r.data)
    for i in range(r.count("points", MIN_POINT_BYTES)):
        if r.pos + MIN_POINT_BYTES > end:
            r.skip(MIN_POINT_BYTES, f"point #{i}")
        (track,) = length.unpack_from(data, r.pos + MIN_POINT_BYTES - 8)
        r.pos += MIN_POINT_BYTES
        r.skip(8 * track, f"point #{i}'s track of {track} entries")
    r.finish()


def _check_rigs_frames_binary(summary: ModelSummary) -> None:
    folder = summary.folder
    r = _Reader(folder / "rigs.bin")
    rig_ids = set()
    for i in range(r.count("rigs", 8)):
        rig_id, num_sensors = r.take("II", f"rig #{i}")
        for k in range(num_sensors):
            sensor_type, sensor_id = r.take("iI", f"rig {rig_id}'s sensor #{k}")
            if sensor_type == 0 and sensor_id not in summary.camera_ids:
                raise ReconstructionError(r.path, f"rig {rig_id} has camera {sensor_id}, expected one of the cameras "
                                          f"in cameras.bin ({sorted(summary.camera_ids)})")
            if k > 0:
                (has_pose,) = r.take("B", f"rig {rig_id}'s sensor {sensor_id}")
                if has_pose:
                    _finite(r.take("7d", f"rig {rig_id}'s sensor {sensor_id} pose"), r.path,
                            f"rig {rig_id} sensor {sensor_id} pose")
        rig_ids.add(rig_id)
    r.finish()

    r = _Reader(folder / "frames.bin")
    for i in range(r.count("frames", 4 + 4 + 56 + 4)):
        frame_id, rig_id = r.take("II", f"frame #{i}")
        _finite(r.take("7d", f"frame {frame_id}'s pose"), r.path, f"frame {frame_id} pose")
        if rig_id not in rig_ids:
            raise ReconstructionError(r.path, f"frame {frame_id} refers to rig {rig_id}, expected one of the rigs in "
                                      f"rigs.bin ({sorted(rig_ids)})")
        (num_data,) = r.take("I", f"frame {frame_id}'s number of data ids")
        r.skip(16 * num_data, f"frame {frame_id}'s {num_data} data ids")
    r.finish()


def _utf8_text(path: Path) -> str:
    """The file as text, strictly: pycolmap hands image names to Python as UTF-8 and fails on anything else."""
    data = path.read_bytes()
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as e:
        line = data.count(b"\n", 0, e.start) + 1
        raise ReconstructionError(path, f"line {line}: not UTF-8 text (byte {e.start})") from None


def _data_lines(path: Path):
    """(line number, stripped text) of a COLMAP text file, comments and blank lines skipped."""
    with open(path, "rb") as fh:
        for number, raw in enumerate(fh, 1):
            try:  # strictly: pycolmap hands image names to Python as UTF-8 and fails on anything else
                line = raw.decode("utf-8").strip()
            except UnicodeDecodeError as e:
                raise ReconstructionError(path, f"line {number}: not UTF-8 text (byte {e.start} of the line: "
                                          f"{raw[:40]!r})") from None
            if line and not line.startswith("#"):
                yield number, line


def _numbers(path: Path, number: int, tokens: list[str], what: str, kind=float):
    try:
        values = [kind(t) for t in tokens]
    except ValueError:
        raise ReconstructionError(path, f"line {number}: {what}: expected numbers, got {' '.join(tokens)!r}") from None
    if kind is float:
        _finite(values, path, f"line {number}: {what}")
    return values


def _check_text(summary: ModelSummary) -> None:
    folder = summary.folder
    path = folder / "cameras.txt"
    for number, line in _data_lines(path):
        tokens = line.split()
        if len(tokens) < 4:
            raise ReconstructionError(path, f"line {number}: expected CAMERA_ID MODEL WIDTH HEIGHT PARAMS[], got {line!r}")
        camera_id, width, height = _numbers(path, number, [tokens[0], tokens[2], tokens[3]], "id, width, height", int)
        expected = PARAMS_BY_NAME.get(tokens[1])
        if expected is None:
            raise ReconstructionError(path, f"line {number}: camera model {tokens[1]!r}, expected one of "
                                      f"{sorted(PARAMS_BY_NAME)}")
        if len(tokens) - 4 != expected:
            raise ReconstructionError(path, f"line {number}: camera {camera_id} ({tokens[1]}) has {len(tokens) - 4} "
                                      f"parameters, expected {expected}")
        _numbers(path, number, tokens[4:], f"camera {camera_id} parameters")
        if width <= 0 or height <= 0 or camera_id in summary.camera_ids:
            raise ReconstructionError(path, f"line {number}: camera {camera_id}: expected a unique id and a positive "
                                      f"size, got {width}x{height}")
        summary.camera_ids.add(camera_id)

    # images.txt: one pose line, then one line of 2D points that may be empty (COLMAP reads it raw).
    path = folder / "images.txt"
    lines = _utf8_text(path).splitlines()
    i = 0
    while i < len(lines):
        line = lines[i].strip()
        i += 1
        if not line or line.startswith("#"):
            continue
        tokens = line.split(maxsplit=9)
        if len(tokens) < 10:
            raise ReconstructionError(path, f"line {i}: expected IMAGE_ID QW QX QY QZ TX TY TZ CAMERA_ID NAME, got {line!r}")
        image_id, camera_id = _numbers(path, i, [tokens[0], tokens[8]], "image id, camera id", int)
        _numbers(path, i, tokens[1:8], f"image {image_id} pose")
        points = lines[i].split() if i < len(lines) else []
        i += 1
        if len(points) % 3:
            raise ReconstructionError(path, f"line {i}: image {image_id}'s 2D points: expected triples X Y POINT3D_ID, "
                                      f"got {len(points)} numbers")
        summary.image_camera_ids[image_id] = camera_id
        summary.image_names[image_id] = tokens[9]

    path = folder / "points3D.txt"
    # One line per point: parsing every line here would repeat pycolmap's read in Python; the first
    # and the last data lines catch a wrong format and a truncated file.
    first = next(_data_lines(path), None)
    last = _last_line(path)
    for number, line in ([first] if first else []) + ([last] if last else []):
        tokens = line.split()
        if len(tokens) < 8 or (len(tokens) - 8) % 2:
            raise ReconstructionError(path, f"{'line ' + str(number) if number else 'last line'}: expected "
                                      f"POINT3D_ID X Y Z R G B ERROR TRACK[] (IMAGE_ID POINT2D_IDX pairs), "
                                      f"got {len(tokens)} values")
        _numbers(path, number, tokens[1:8], "point position, colour and error")


def _last_line(path: Path, window: int = 1 << 16):
    """(0, last data line) read from the end of the file, or None for a file without data lines."""
    with open(path, "rb") as fh:
        fh.seek(0, 2)
        size = fh.tell()
        fh.seek(max(0, size - window))
        tail = fh.read().decode("utf-8", errors="replace")
    for line in reversed(tail.splitlines()):
        line = line.strip()
        if line and not line.startswith("#"):
            return 0, line
    return None
