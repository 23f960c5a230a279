"""Stage records skip finished work without reading it again, and still see every change."""
import os
import time

from colmap_bridge.pipeline import stages
from colmap_bridge.pipeline.stages import StageRunner


def _copy_stage(src, dst):
    def fn(resume):
        dst.write_bytes(src.read_bytes()[::-1])
        return {"bytes": dst.stat().st_size}
    return fn


def _run(root, src, dst):
    return StageRunner(root).run("copy", _copy_stage(src, dst), inputs=[src], params={"k": 1}, outputs=[dst])


def test_unchanged_files_are_not_hashed_again_and_changes_are_seen(tmp_path, monkeypatch):
    monkeypatch.setattr(stages, "RACY_NS", 50_000_000)
    hashed = []
    real = stages.file_digest
    monkeypatch.setattr(stages, "file_digest", lambda p: hashed.append(p.name) or real(p))
    src, dst = tmp_path / "in.bin", tmp_path / "out.bin"
    src.write_bytes(b"abcdef" * 1000)
    time.sleep(0.1)
    assert _run(tmp_path, src, dst).ran
    time.sleep(0.1)  # the output is remembered once it is older than RACY_NS
    assert not _run(tmp_path, src, dst).ran
    hashed.clear()
    assert not _run(tmp_path, src, dst).ran
    assert hashed == []  # a skip costs stat calls only

    # same size, same modification time, other content: the change time gives it away
    st = src.stat()
    src.write_bytes(b"ABCDEF" * 1000)
    os.utime(src, ns=(st.st_atime_ns, st.st_mtime_ns))
    time.sleep(0.1)
    assert _run(tmp_path, src, dst).ran
    assert dst.read_bytes() == (b"ABCDEF" * 1000)[::-1]

    time.sleep(0.1)
    assert not _run(tmp_path, src, dst).ran
    st = dst.stat()
    dst.write_bytes(b"x" * st.st_size)  # an output spoiled behind the record's back
    os.utime(dst, ns=(st.st_atime_ns, st.st_mtime_ns))
    assert _run(tmp_path, src, dst).ran
    assert dst.read_bytes() == (b"ABCDEF" * 1000)[::-1]


def test_a_file_written_just_before_its_digest_is_not_remembered(tmp_path):
    src, dst = tmp_path / "in.bin", tmp_path / "out.bin"
    src.write_bytes(b"123")
    runner = StageRunner(tmp_path)
    runner.run("copy", _copy_stage(src, dst), inputs=[src], params={}, outputs=[dst])
    assert "in.bin" not in runner.digests.entries and "out.bin" not in runner.digests.entries  # both too fresh
