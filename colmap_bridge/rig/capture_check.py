"""The capture check: every image of every frame read before any work starts.

A header gives an image's size but not its pixels, so a truncated or damaged file passes
``load_capture`` and would otherwise reach feature extraction as an image with no features,
failing minutes later with a message about depth ranges or sparse points. Here each image is
read whole, its container checked (PNG chunks and CRCs to IEND, JPEG end marker, BMP pixel
array length), decoded, and compared with its camera: decoded size, bit depth, channels.
All problems are collected and reported together, one line per file.

Missing cameras are a policy (:class:`MissingPolicy`) applied while the capture is read.
"""
from __future__ import annotations

import contextlib
import os
import struct
import sys
import zlib
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from enum import StrEnum
from pathlib import Path

import numpy as np

from ..errors import CaptureError
from .model import Role

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
SUPPORTED_DEPTHS = {np.dtype(np.uint8): 8, np.dtype(np.uint16): 16}
SUPPORTED_CHANNELS = {1: "grey", 3: "colour", 4: "colour with alpha"}


class MissingPolicy(StrEnum):
    """What to do with a frame that lacks an image of some camera."""

    FAIL = "fail"  # stop, listing every missing image
    SKIP_FRAME = "skip-frame"  # leave such frames out
    SKIP_CAMERA = "skip-camera"  # leave out every camera missing from some frame


@dataclass(frozen=True)
class Problem:
    file: Path
    field: str
    message: str

    def line(self) -> str:
        return str(CaptureError(self.message, file=self.file, field=self.field))


class CaptureCheckError(CaptureError):
    """Several capture problems: ``str()`` is the first (one line, for logs and manifests) with a
    count of the others; ``lines`` has one line per problem, which the CLI prints."""

    def __init__(self, problems: list[Problem]):
        self.problems = list(problems)
        first = self.problems[0]
        more = len(self.problems) - 1
        super().__init__(first.message + (f" (and {more} more problem{'s' * (more > 1)})" if more else ""),
                         file=first.file, field=first.field)

    @property
    def lines(self) -> list[str]:
        return [p.line() for p in self.problems]


def resolve_missing(frames: dict[str, dict[str, Path]], keys: list[str], cameras: list[str], policy: MissingPolicy,
                    hint) -> tuple[list[str], list[str], list[str]]:
    """Apply ``policy`` to the frames' missing images: (frame keys kept, cameras left out, notes).
    ``hint(key, camera)`` says which file was expected (or ""). Raises a CaptureCheckError listing
    every missing image under "fail", or when the policy would leave nothing."""
    policy = MissingPolicy(policy)
    missing = [(k, c) for k in keys for c in cameras if c not in frames[k]]
    if not missing:
        return keys, [], []

    def problem(k: str, c: str, tail: str = "") -> Problem:
        folder = next(iter(frames[k].values())).parent
        return Problem(folder, f"frame {k}", f"frame {k} has no image of camera {c}{hint(k, c)}{tail}")

    if policy is MissingPolicy.FAIL:
        tail = "; --missing skip-frame or skip-camera goes on without it"
        raise CaptureCheckError([problem(k, c, tail) for k, c in missing])
    if policy is MissingPolicy.SKIP_FRAME:
        bad = sorted({k for k, _ in missing}, key=keys.index)
        kept = [k for k in keys if k not in bad]
        if not kept:
            raise CaptureCheckError([problem(k, c, "; no frame has every camera, so skip-frame leaves nothing")
                                     for k, c in missing])
        notes = [f"frame {k} left out (--missing skip-frame): no image of camera "
                 f"{', '.join(c for kk, c in missing if kk == k)}" for k in bad]
        return kept, [], notes
    gone = sorted({c for _, c in missing}, key=cameras.index)
    if len(gone) == len(cameras):
        raise CaptureCheckError([problem(k, c, "; every camera misses some frame, so skip-camera leaves nothing")
                                 for k, c in missing])
    notes = [f"camera {c} left out (--missing skip-camera): no image in frame "
             f"{', '.join(k for k, cc in missing if cc == c)}" for c in gone]
    return keys, gone, notes


@contextlib.contextmanager
def quiet_fd2():
    """Send what C libraries write to file descriptor 2 (libpng's "IDAT: Read error" and the like)
    to /dev/null: the check reports each damaged file in its own words, and the decoder's lines,
    which name no file, would only mislead."""
    try:
        sys.stderr.flush()
        saved = os.dup(2)
    except (OSError, ValueError, AttributeError):
        yield  # no real fd 2 (some embedded interpreters): nothing to silence
        return
    null = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(null, 2)
        yield
    finally:
        os.dup2(saved, 2)
        os.close(saved)
        os.close(null)


def container_problem(data: bytes) -> str | None:
    """What is wrong with the file's container, judged from its bytes alone (None: nothing found).
    Decoders are lenient with damaged files (libjpeg fills a cut-off image with grey), so the
    structure is checked first."""
    if data[:8] == PNG_SIGNATURE:
        return _png_problem(data)
    if data[:2] == b"\xff\xd8":
        # the end-of-image marker, allowing padding some cameras append
        return None if b"\xff\xd9" in data[-64:] else "JPEG has no end-of-image marker (file truncated)"
    if data[:2] == b"BM":
        if len(data) < 54:
            return f"BMP header cut off at {len(data)} bytes (file truncated)"
        offset = struct.unpack("<I", data[10:14])[0]
        w, h = struct.unpack("<ii", data[18:26])
        bits, compression = struct.unpack("<HI", data[28:34])
        if compression == 0 and w > 0 and bits in (1, 4, 8, 16, 24, 32):
            need = offset + ((w * bits + 31) // 32) * 4 * abs(h)
            if len(data) < need:
                return f"BMP pixel data needs {need} bytes, the file has {len(data)} (file truncated)"
    return None


def _png_problem(data: bytes) -> str | None:
    pos = 8
    while True:
        if pos + 8 > len(data):
            return f"PNG ends at byte {len(data)} before its IEND chunk (file truncated)"
        length, kind = struct.unpack(">I4s", data[pos:pos + 8])
        end = pos + 12 + length
        if end > len(data):
            return (f"PNG chunk {kind.decode('latin-1')!r} at byte {pos} needs {length} bytes, the file ends "
                    f"{len(data) - pos - 8} bytes later (file truncated)")
        crc = struct.unpack(">I", data[end - 4:end])[0]
        if zlib.crc32(data[pos + 4:end - 4]) != crc:
            return f"PNG chunk {kind.decode('latin-1')!r} at byte {pos} fails its CRC (file damaged)"
        if kind == b"IEND":
            return None
        pos = end


@dataclass(frozen=True)
class ImageFacts:
    width: int
    height: int
    bits: int
    channels: int


def inspect_image(path: Path) -> ImageFacts | str:
    """The decoded image's facts, or what is wrong with the file (one phrase)."""
    import cv2

    try:
        data = Path(path).read_bytes()
    except OSError as e:
        return f"cannot be read ({e.strerror})"
    if not data:
        return "file is empty"
    if (problem := container_problem(data)) is not None:
        return problem
    img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    if img is None or img.size == 0:
        return "cannot be decoded (damaged or truncated image file)"
    channels = 1 if img.ndim == 2 else img.shape[2]
    if img.dtype not in SUPPORTED_DEPTHS:
        return f"has {img.dtype} pixels; supported are 8-bit and 16-bit unsigned"
    if channels not in SUPPORTED_CHANNELS:
        return f"has {channels} channels; supported are 1 (grey), 3 (colour) and 4 (colour with alpha)"
    return ImageFacts(img.shape[1], img.shape[0], SUPPORTED_DEPTHS[img.dtype], channels)


@dataclass
class CaptureCheck:
    """What the check found in a capture that passed it."""

    images: int = 0
    notes: list[str] = field(default_factory=list)

    def to_dict(self) -> dict:
        return {"images": self.images, "notes": list(self.notes)}


def check_capture(capture, *, threads: int | None = None) -> CaptureCheck:
    """Decode every image of every frame of ``capture`` and compare it with its camera. Raises a
    CaptureCheckError listing every problem; returns the counts and notes (images converted,
    frames or cameras left out by the missing policy) for the rig report."""
    jobs = [(frame.key, cam, path) for frame in capture.frames for cam, path in frame.images.items()]
    threads = threads or min(4, os.cpu_count() or 1)
    with quiet_fd2(), ThreadPoolExecutor(max_workers=threads) as pool:  # cv2 decodes without the GIL
        facts = list(pool.map(lambda job: inspect_image(job[2]), jobs))
    problems: list[Problem] = []
    colour_for_grey: dict[str, int] = {}
    sixteen: dict[str, int] = {}
    for (key, cam, path), got in zip(jobs, facts):
        if isinstance(got, str):
            problems.append(Problem(path, "image", got))
            continue
        calibrated = capture.rig.camera(cam)
        if (got.width, got.height) != (calibrated.width, calibrated.height):
            problems.append(Problem(path, "image size", f"decodes to {got.width}x{got.height}, camera {cam} is "
                                                         f"{calibrated.width}x{calibrated.height}"))
        if got.channels >= 3 and capture.rig.roles[cam] is Role.STEREO:
            colour_for_grey[cam] = colour_for_grey.get(cam, 0) + 1
        if got.bits == 16:
            sixteen[cam] = sixteen.get(cam, 0) + 1
    if problems:
        raise CaptureCheckError(problems)
    notes = list(getattr(capture, "check_notes", []))
    if colour_for_grey:
        notes.append(_per_cameras(colour_for_grey, "colour image(s) for a grey (stereo) camera",
                                  "colour image(s) for grey (stereo) cameras", "converted to grey for matching"))
    if sixteen:
        notes.append(_per_cameras(sixteen, "16-bit image(s)", "16-bit image(s)", "read as 8-bit for matching"))
    return CaptureCheck(images=len(jobs), notes=notes)


def _per_cameras(counts: dict[str, int], one: str, several: str, done: str, shown: int = 6) -> str:
    """One note for every camera it applies to (a ring of colour cameras is one line, not sixteen)."""
    if len(counts) == 1:
        ((cam, n),) = counts.items()
        return f"camera {cam}: {n} {one}, {done}"
    names = list(counts)
    listed = ", ".join(names[:shown]) + (f" and {len(names) - shown} more" if len(names) > shown else "")
    return f"cameras {listed}: {sum(counts.values())} {several}, {done}"


def report_findings(check: CaptureCheck, capture) -> list:
    """The check's lines for the rig report (info findings under the subject "capture")."""
    from .validate import Finding, Level

    cams = {c for f in capture.frames for c in f.images}
    head = (f"{check.images} image(s) in {len(capture.frames)} frame(s) of {len(cams)} camera(s) decode whole "
            f"and match their cameras")
    return [Finding(Level.INFO, "capture", line) for line in [head, *check.notes]]
