"""A sparse model's counts checked against its files' sizes before pycolmap reads them.

pycolmap reads a COLMAP binary model entry by entry and trusts every count: a huge number of
points, 2D points or track entries (a flipped byte, a truncated copy, a record shifted so that
its next "count" is other bytes) makes it loop past the end of the file for hours or allocate
gigabytes; an image name that is not UTF-8 fails only when Python first asks for it. This walk
reads the counts, one per record, the record sizes they imply and the names, and stops at the
first that the file cannot hold, naming the file and the record. The other values (ids, models,
poses) are pycolmap's to judge; it raises on those.
"""
from __future__ import annotations

import struct
from pathlib import Path

from ..errors import WorkspaceError

U32, U64 = struct.Struct("<I"), struct.Struct("<Q")
CAMERA_MIN_B = 4 + 4 + 8 + 8  # id, model, width, height (the parameters follow, their count by model)
IMAGE_HEAD_B = 4 + 7 * 8 + 4  # id, pose, camera id; then a NUL-terminated name and the 2D points
POINT2D_B = 8 + 8 + 8  # x, y, point3D id
POINT_HEAD_B = 8 + 3 * 8 + 3 + 8  # id, xyz, rgb, error; then the track length and its entries
TRACK_ENTRY_B = 4 + 4  # image id, point2D index
FRAME_HEAD_B = 4 + 4 + 7 * 8  # id, rig id, pose; then the data ids
DATA_ID_B = 4 + 4 + 8  # sensor type, sensor id, data id


class _Walk:
    def __init__(self, path: Path):
        self.path, self.data, self.pos = path, path.read_bytes(), 0

    def fail(self, what: str, need: int):
        raise WorkspaceError(f"{what} needs {need} bytes at byte {self.pos}, the file has {len(self.data) - self.pos} "
                             f"left (truncated or corrupt model)", file=self.path, field="sparse model")

    def skip(self, n: int, what: str) -> None:
        if self.pos + n > len(self.data):
            self.fail(what, n)
        self.pos += n

    def number(self, fmt: struct.Struct, what: str) -> int:
        if self.pos + fmt.size > len(self.data):
            self.fail(what, fmt.size)
        (n,) = fmt.unpack_from(self.data, self.pos)
        self.pos += fmt.size
        return n

    def count(self, what: str, min_entry_b: int) -> int:
        n = self.number(U64, f"the number of {what}")
        if n * min_entry_b > len(self.data) - self.pos:
            self.fail(f"{n} {what}", n * min_entry_b)
        return n

    def name(self, what: str) -> None:
        end = self.data.find(b"\0", self.pos)
        if end < 0:
            self.fail(f"{what} (NUL-terminated)", len(self.data) - self.pos + 1)
        try:  # pycolmap hands names to Python as UTF-8 and fails on anything else, late
            self.data[self.pos:end].decode("utf-8")
        except UnicodeDecodeError as e:
            raise WorkspaceError(f"{what} is not UTF-8 text (byte {self.pos + e.start}: "
                                 f"{self.data[self.pos:end][:40]!r})", file=self.path, field="sparse model") from None
        self.pos = end + 1

    def finish(self) -> None:
        if self.pos != len(self.data):
            raise WorkspaceError(f"the last record ends at byte {self.pos}, the file goes on for {len(self.data) - self.pos} "
                                 f"more (corrupt model)", file=self.path, field="sparse model")


def _check_utf8_lines(path: Path) -> None:
    data = path.read_bytes()
    try:
        data.decode("utf-8")
    except UnicodeDecodeError as e:
        line = data.count(b"\n", 0, e.start) + 1
        raise WorkspaceError(f"line {line}: not UTF-8 text (byte {e.start})", file=path, field="sparse model") from None


def _walk_records(w: _Walk, record: str, head: int, named: bool, count: struct.Struct, entry: int) -> None:
    """A file of records, each a fixed head, maybe a name, and a counted run of fixed-size entries."""
    for i in range(w.count(f"{record}s", head + named + count.size)):
        w.skip(head, f"{record} #{i}")
        if named:
            w.name(f"{record} #{i}'s name")
        n = w.number(count, f"{record} #{i}'s number of entries")
        w.skip(n * entry, f"{record} #{i}'s {n} entries")
    w.finish()


def check_model_files(sparse: Path) -> None:
    """Raise a WorkspaceError naming the file whose counts its size cannot hold, or whose names are
    not UTF-8 (text files are otherwise left to pycolmap, whose reads of them end with the file;
    missing files too)."""
    sparse = Path(sparse)
    for name in ("cameras.txt", "images.txt", "points3D.txt"):
        if (sparse / name).is_file():
            _check_utf8_lines(sparse / name)
    if (sparse / "cameras.bin").is_file():
        w = _Walk(sparse / "cameras.bin")
        w.count("cameras", CAMERA_MIN_B)
    # (file, record, its fixed head, a NUL-terminated name after it?, the count after that, bytes per entry)
    for file, record, head, named, count, entry in (
            ("images.bin", "image", IMAGE_HEAD_B, True, U64, POINT2D_B),
            ("points3D.bin", "point", POINT_HEAD_B, False, U64, TRACK_ENTRY_B),
            ("frames.bin", "frame", FRAME_HEAD_B, False, U32, DATA_ID_B)):
        if (sparse / file).is_file():
            _walk_records(_Walk(sparse / file), record, head, named, count, entry)
    if (sparse / "rigs.bin").is_file():
        w = _Walk(sparse / "rigs.bin")
        for i in range(w.count("rigs", 4 + 4)):
            w.skip(4, f"rig #{i}")
            n = w.number(U32, f"rig #{i}'s number of sensors")
            if n * 8 > len(w.data) - w.pos:
                w.fail(f"rig #{i}'s {n} sensors", n * 8)
            for k in range(n):
                w.skip(8, f"rig #{i}'s sensor #{k}")
                if k > 0:
                    has_pose = w.number(struct.Struct("<B"), f"rig #{i}'s sensor #{k}")
                    w.skip(7 * 8 if has_pose else 0, f"rig #{i}'s sensor #{k} pose")
        w.finish()
