"""``batch`` on Dask: a 4-frame sequence on a LocalCluster of 2 workers equals ``reconstruct``'s, a worker
killed mid-frame loses nothing, a frame that keeps failing gets its record, a rerun does nothing, a
worker that cannot see the data is named. Frames are 320x256, matched at 128 pixels, to stay fast."""
import hashlib
import json
import os
import re
import shutil
import signal
import sqlite3
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from colmap_bridge import ReconstructOptions, batch, reconstruct
from colmap_bridge.cli import main
from colmap_bridge.cluster import select_frames
from colmap_bridge.cluster.workers import connect, plan_local
from colmap_bridge.errors import BridgeError

# what `--matchers patchmatch --max-image-size 128 --gt none` gives on the command line
OPTIONS = ReconstructOptions(max_image_size=128, matchers=("patchmatch",), gt=None)
KEYS = ["000", "001", "002", "003"]
# what records how a run went (times, attempts), not what it made
RUN_RECORDS = ("logs/", "stages/", "timings.json", "manifest.json")
# COLMAP's feature database: equal tables, but SQLite's pages depend on the order threads wrote rows
DATABASE = "workspace/distorted/database.db"


@pytest.fixture(scope="module")
def sequence(tmp_path_factory) -> Path:
    from samples.synthetic import synthesize_capture

    return synthesize_capture(tmp_path_factory.mktemp("seq") / "cap", width=320, height=256, frames=len(KEYS))


@pytest.fixture(scope="module")
def sequential(sequence, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("sequential") / "out"
    reconstruct(sequence, out, OPTIONS)
    return out


@pytest.fixture(scope="module")
def scheduler():
    """A LocalCluster of 2 one-thread workers, shared by the tests that pass its address."""
    with connect(scheduler=None, frames=2, workers=2, threads=1, retries=2) as conn:
        yield conn.scheduler


def _tables(path: Path) -> dict:
    with sqlite3.connect(path) as con:
        names = [n for (n,) in con.execute("select name from sqlite_master where type='table'")]
        return {n: sorted(con.execute(f"select * from {n}").fetchall(), key=repr) for n in names}


def frame_files(out: Path, key: str) -> dict[str, str]:
    root = out / f"frame_{key}"
    files = {}
    for p in sorted(root.rglob("*")):
        rel = p.relative_to(root).as_posix()
        if p.is_file() and not rel.startswith(RUN_RECORDS) and rel not in RUN_RECORDS:
            files[rel] = hashlib.sha256(p.read_bytes()).hexdigest()
    return files


def assert_same_frames(a: Path, b: Path, keys=KEYS):
    for key in keys:
        fa, fb = frame_files(a, key), frame_files(b, key)
        assert fa.keys() == fb.keys(), (key, fa.keys() ^ fb.keys())
        differ = [n for n in fa if fa[n] != fb[n] and n != DATABASE]
        assert not differ, (key, differ)
        assert _tables(a / f"frame_{key}" / DATABASE) == _tables(b / f"frame_{key}" / DATABASE)
        assert len(fa) > 40 and "mesh.ply" in fa and "fused.ply" in fa


def _no_temporaries(root: Path):
    left = [p for p in root.rglob("*") if p.name.startswith((".tmp-", ".old-", ".colmap-bridge-probe-"))]
    assert not left, left


def _mtimes(out: Path) -> dict[str, int]:
    return {p.relative_to(out).as_posix(): p.stat().st_mtime_ns for p in out.rglob("*") if p.is_file()}


# --- the sequence on two workers; a rerun from the command line --------------------------------------


@pytest.fixture(scope="module")
def batched(sequence, tmp_path_factory):
    out = tmp_path_factory.mktemp("batched") / "out"
    return out, batch(sequence, out, OPTIONS, workers=2, threads_per_worker=1)


def test_two_workers_equal_the_sequential_run(batched, sequential):
    out, summary = batched
    assert summary.ok and summary.workers == 2 and summary.threads_per_worker == 1 and not summary.skipped
    assert_same_frames(sequential, out)
    doc = json.loads((out / "manifest.json").read_text())
    assert [f["name"] for f in doc["frames"]] == KEYS and "failed" not in doc
    assert len({f["worker"] for f in doc["frames"]}) == 2  # both workers took frames
    for f in doc["frames"]:
        assert f["ran"] == ["import", "hull", "patchmatch", "fusion", "cleanup", "mesh", "report"]
        assert f["quality"]["manifold"] and f["quality"]["fused_points"] > 1000
        assert set(f["timings"]["stages_s"]) == set(f["ran"]) and f["timings"]["total_s"] > 0
        u = f["usage"]
        assert u["peak_rss_mb"] > 50 and u["bytes_in"] > 100_000 and u["bytes_out"] > u["bytes_in"]
        assert u["wall_s"] >= f["timings"]["total_s"] and u["io_bytes"]["written"] >= u["bytes_out"]
    # the add-on reads the manifest as it reads reconstruct's
    from blender_addon.io.manifest import read_manifest

    assert [f.name for f in read_manifest(out / "manifest.json").frames] == KEYS
    _no_temporaries(out)


def test_a_rerun_from_the_command_line_does_nothing(batched, sequential, sequence, scheduler, capsys):
    """Every stage's record says its inputs, parameters and outputs still hold."""
    out, _ = batched
    before = _mtimes(out)
    code = main(["batch", str(sequence), "-o", str(out), "--scheduler", scheduler, "--matchers", "patchmatch",
                 "--max-image-size", str(OPTIONS.max_image_size), "--gt", "none", "-q"])
    printed = capsys.readouterr().out
    assert code == 0 and f"scheduler {scheduler}" in printed, printed
    assert printed.count("ran nothing (all stages unchanged)") == 4 and "4 frame(s) done (4 unchanged)" in printed
    after = _mtimes(out)
    changed = {k for k in before if before[k] != after.get(k)}
    # stages/digests.json is a cache of file digests: a rerun may remember digests the first run
    # could not (files written within RACY_NS of being hashed), which is no work redone
    assert all(re.fullmatch(r"manifest\.json|frame_\d+/(timings\.json|params\.json|logs/reconstruct\.log"
                            r"|stages/digests\.json)", k) for k in changed), changed
    assert_same_frames(sequential, out)


def test_each_worker_runs_one_frame_with_its_share_of_threads(scheduler):
    from distributed import Client

    def threads():
        import numba

        return os.environ.get("OMP_NUM_THREADS"), os.environ.get("NUMBA_NUM_THREADS"), numba.get_num_threads()

    with Client(scheduler) as client:
        assert set(client.run(threads).values()) == {("1", "1", 1)}
        assert set(client.nthreads().values()) == {1}  # one task slot: one frame at a time


# --- faults -------------------------------------------------------------------------------------------


def _running(out: Path, stage: str) -> str | None:
    for key in KEYS[:2]:
        record = out / f"frame_{key}" / "stages" / f"{stage}.json"
        try:
            if json.loads(record.read_text())["status"] == "running":
                return key
        except (OSError, ValueError, KeyError):
            pass
    return None


def test_a_worker_killed_mid_frame_loses_nothing_and_the_frame_runs_again(sequence, sequential, scheduler, tmp_path):
    out = tmp_path / "out"
    keys = KEYS[:2]  # one frame per worker
    result = {}
    runner = threading.Thread(target=lambda: result.update(summary=batch(
        sequence, out, OPTIONS, scheduler=scheduler, frames=",".join(keys), retries=2)))
    runner.start()
    deadline = time.monotonic() + 120
    victim = None
    while victim is None and time.monotonic() < deadline and runner.is_alive():
        victim = _running(out, "patchmatch")
        time.sleep(0.02)
    assert victim is not None, "no frame was seen in PatchMatch"
    log = out / f"frame_{victim}" / "logs" / "reconstruct.log"
    pid = int(re.findall(r"attempt on worker \S+ \(host \S+, pid (\d+)\)", log.read_text())[-1])
    import_record = (out / f"frame_{victim}" / "stages" / "import.json").read_bytes()
    os.kill(pid, signal.SIGKILL)
    runner.join(timeout=180)
    assert not runner.is_alive()
    summary = result["summary"]
    assert summary.ok and [f["name"] for f in summary.frames] == keys, summary.failed
    text = log.read_text()
    assert len(re.findall(r"attempt on worker", text)) == 2, text
    # the finished import was kept, PatchMatch went on from the maps it had finished
    assert (out / f"frame_{victim}" / "stages" / "import.json").read_bytes() == import_record
    assert "import: unchanged, skipped" in text and "patchmatch: running (resuming)" in text, text
    entry = next(f for f in summary.frames if f["name"] == victim)
    assert "import" not in entry["ran"] and "patchmatch" in entry["ran"]
    assert_same_frames(sequential, out, keys)
    _no_temporaries(out)


@pytest.fixture
def past_the_capture_check(monkeypatch):
    """batch refuses a damaged image before any frame runs (rig/capture_check.py); to see a frame fail
    in its task, as one whose file is damaged after that check would, the up-front check is skipped
    here (the task's own check, on its worker, still runs)."""
    from colmap_bridge.cluster import run as cluster_run
    from colmap_bridge.rig.capture_check import CaptureCheck

    monkeypatch.setattr(cluster_run, "check_before_work", lambda *a, **k: CaptureCheck())


def test_a_frame_that_always_fails_is_recorded_and_the_others_finish(sequence, sequential, scheduler, tmp_path,
                                                                     past_the_capture_check):
    cap = shutil.copytree(sequence, tmp_path / "cap")
    image = cap / "frame_003" / "STEREO_1B_003.png"
    image.write_bytes(image.read_bytes()[:300])  # a truncated copy: the header is whole, the pixels are not
    out = tmp_path / "out"
    summary = batch(cap, out, OPTIONS, scheduler=scheduler, frames="002-003", retries=1)
    assert [f["name"] for f in summary.frames] == ["002"] and not summary.ok
    (failure,) = summary.failed
    assert failure["name"] == "003" and failure["stage"] == "reconstruct" and failure["attempts"] == 2
    assert "CaptureCheckError" in failure["error"] and "STEREO_1B_003.png" in failure["error"]
    assert "truncated" in failure["error"]
    log = out / failure["log"]
    assert "Traceback" in log.read_text() and "STEREO_1B_003.png" in log.read_text()
    doc = json.loads((out / "manifest.json").read_text())
    assert doc["failed"] == [failure] and [f["name"] for f in doc["frames"]] == ["002"]
    from blender_addon.io.manifest import read_manifest

    assert [f.name for f in read_manifest(out / "manifest.json").frames] == ["002"]
    # the image is mended: the next run does frame 003 only, and its failure record goes
    shutil.copy(sequence / "frame_003" / "STEREO_1B_003.png", image)
    again = batch(cap, out, OPTIONS, scheduler=scheduler, frames="002-003")
    assert again.ok and again.skipped == ["002"]
    doc = json.loads((out / "manifest.json").read_text())
    assert "failed" not in doc and [f["name"] for f in doc["frames"]] == ["002", "003"]


def test_cli_exit_code_3_when_a_frame_failed(sequence, scheduler, tmp_path, capsys, past_the_capture_check):
    cap = shutil.copytree(sequence, tmp_path / "cap")
    image = cap / "frame_001" / "TEXTURE_2C_001.png"
    image.write_bytes(image.read_bytes()[:300])
    code = main(["batch", str(cap), "-o", str(tmp_path / "out"), "--scheduler", scheduler, "--frames", "001",
                 "--retries", "0", "--matchers", "patchmatch", "--max-image-size", "128", "--gt", "none", "-q"])
    out = capsys.readouterr().out
    assert code == 3 and "frame 001: FAILED in reconstruct" in out and "TEXTURE_2C_001.png" in out, out


def test_cancel_keeps_what_finished(sequence, sequential, scheduler, tmp_path):
    from colmap_bridge.cancel import CancelToken, Cancelled

    out = shutil.copytree(sequential, tmp_path / "out")
    (out / "manifest.json").unlink()
    token = CancelToken()
    with pytest.raises(Cancelled):
        batch(sequence, out, OPTIONS, scheduler=scheduler, cancel=token,
              on_frame=lambda entry: token.cancel())
    doc = json.loads((out / "manifest.json").read_text())
    assert 1 <= len(doc["frames"]) < len(KEYS) and "failed" not in doc


# --- data placement -----------------------------------------------------------------------------------


def _can_hide_paths() -> bool:
    try:
        return subprocess.run(["unshare", "-rm", "true"], capture_output=True, timeout=10).returncode == 0
    except (OSError, subprocess.TimeoutExpired):
        return False


@pytest.mark.skipif(not _can_hide_paths(), reason="needs unshare(1) with user and mount namespaces")
@pytest.mark.parametrize("hidden", ["capture", "out"])
def test_a_worker_that_cannot_see_the_data_is_named(hidden, sequence, tmp_path):
    """A worker in its own mount namespace, an empty tmpfs over one folder: like a machine without the
    shared mount (for OUT: the same path, a different disk)."""
    from distributed import Client, LocalCluster

    cap = shutil.copytree(sequence, tmp_path / "data" / "cap")
    out = tmp_path / "out"
    out.mkdir()
    cover = {"capture": cap.parent, "out": out}[hidden]
    with LocalCluster(n_workers=0, processes=True, dashboard_address=":0") as cluster, Client(cluster) as client:
        script = 'mount -t tmpfs none "$1" && exec "$2" -m distributed.cli.dask_worker "$3" --nthreads 1 --no-nanny'
        worker = subprocess.Popen(["unshare", "-rm", "sh", "-c", script, "sh", str(cover), sys.executable,
                                   cluster.scheduler_address], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        try:
            client.wait_for_workers(1, timeout=60)
            (address,) = client.scheduler_info()["workers"]
            with pytest.raises(BridgeError) as error:
                batch(cap, out, OPTIONS, scheduler=cluster.scheduler_address)
        finally:
            worker.terminate()
            worker.wait(timeout=30)
    message = str(error.value)
    assert f"worker {address}" in message
    if hidden == "capture":
        assert str(cap) in message and "cannot use the capture folder" in message
    else:
        assert "does not see" in message and str(out) in message
    assert not any(out.iterdir())  # no frame ran, no probe left


# --- delivery: the add-on's process after each frame ---------------------------------------------------


def test_deliver_runs_the_addon_process_per_frame_and_a_rerun_skips_it(sequence, sequential, scheduler, tmp_path):
    pytest.importorskip("bpy")
    out = shutil.copytree(sequential, tmp_path / "out")  # reconstructed already: only the deliverable runs
    deliver = tmp_path / "deliver"
    summary = batch(sequence, out, OPTIONS, scheduler=scheduler, frames="001", deliver=deliver,
                    deliver_args=("--resolution", "256", "--formats", "glb,obj"))
    (entry,) = summary.frames
    assert entry["ran"] == [] and entry["delivered"] and entry["deliverable"] == str(deliver / "frame_001")
    models = deliver / "frame_001" / "models"
    assert (models / "frame_001.glb").stat().st_size > 10_000 and (models / "frame_001.obj").is_file()
    assert entry["deliver_usage"]["peak_rss_mb"] > 50
    assert json.loads((out / "frame_001" / "manifest.json").read_text())["frames"][0]["mesh"] == "mesh.ply"
    glb = (models / "frame_001.glb").read_bytes()
    again = batch(sequence, out, OPTIONS, scheduler=scheduler, frames="001", deliver=deliver,
                  deliver_args=("--resolution", "256", "--formats", "glb,obj"))
    assert again.skipped == ["001"] and (models / "frame_001.glb").read_bytes() == glb
    doc = json.loads((out / "manifest.json").read_text())
    assert next(f for f in doc["frames"] if f["name"] == "001")["deliverable"] == str(deliver / "frame_001")


def test_a_failing_deliverable_is_recorded_with_the_frame_kept(sequence, sequential, scheduler, tmp_path):
    out = shutil.copytree(sequential, tmp_path / "out")
    summary = batch(sequence, out, OPTIONS, scheduler=scheduler, frames="000", deliver=tmp_path / "d", retries=0,
                    deliver_command=f"{sys.executable} -c 'import sys; print(\"no Blender here\"); sys.exit(4)' "
                                    "{frame_dir} {target}")
    (failure,) = summary.failed
    assert failure["stage"] == "deliver" and "code 4" in failure["error"] and "no Blender here" in failure["error"]
    doc = json.loads((out / "manifest.json").read_text())
    assert [f["name"] for f in doc["frames"]] == KEYS and doc["failed"][0]["name"] == "000"


# --- options ------------------------------------------------------------------------------------------


def test_frame_specs(tmp_path):
    keys = ["000", "001", "002", "010", "011"]
    assert select_frames(None, keys, root=tmp_path) == tuple(keys)
    assert select_frames("0-2,11", keys, root=tmp_path) == ("000", "001", "002", "011")
    assert select_frames("010-011,000", keys, root=tmp_path) == ("000", "010", "011")
    assert select_frames(["001"], keys, root=tmp_path) == ("001",)
    for bad, needle in (("5-9", "holds no frame"), ("012", "no frame '012'"), ("", "no frames")):
        with pytest.raises(BridgeError, match=needle):
            select_frames(bad, keys, root=tmp_path)


def test_local_cluster_sizing_stays_within_the_cores():
    assert plan_local(100, cores=16) == plan_local(100, cores=16, threads=1)
    p = plan_local(100, cores=16)
    assert (p.workers, p.threads_per_worker) == (16, 1)
    p = plan_local(4, cores=16)  # a short sequence: fewer, wider workers
    assert (p.workers, p.threads_per_worker) == (4, 4)
    p = plan_local(100, cores=16, threads=4)
    assert (p.workers, p.threads_per_worker) == (4, 4)
    p = plan_local(100, cores=16, workers=3)
    assert (p.workers, p.threads_per_worker) == (3, 5)
    assert plan_local(1, cores=1).workers == 1


@pytest.mark.parametrize("argv, needle", [
    (["--workers", "0"], "'workers'"),
    (["--retries", "-1"], "'retries'"),
    (["--frames", "7-9"], "holds no frame"),
    (["--scheduler", "tcp://127.0.0.1:9", "--workers", "2"], "--workers without --scheduler"),
    (["--force", "delivr"], "delivr"),
])
def test_cli_bad_input_exits_2_with_one_line(sequence, tmp_path, capsys, argv, needle):
    code = main(["batch", str(sequence), "-o", str(tmp_path / "out"), "-q"] + argv)
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and needle in err and "Traceback" not in err, err


def test_cli_unreachable_scheduler_exits_2(sequence, tmp_path, capsys, monkeypatch):
    import colmap_bridge.cluster.workers as workers

    monkeypatch.setattr(workers, "CONNECT_TIMEOUT_S", 2)
    code = main(["batch", str(sequence), "-o", str(tmp_path / "out"), "--scheduler", "tcp://127.0.0.1:9", "-q"])
    err = capsys.readouterr().err.strip()
    assert code == 2 and "scheduler" in err and len(err.splitlines()) == 1, err
