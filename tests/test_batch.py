"""Batches on a real Dask cluster: a scheduler and two worker processes on 127.0.0.1."""

import json
import os
import re
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import OpenEXR
import pytest

from conftest import MOCAP
from usdsprite import errors

BIN = Path(sys.executable).parent


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _manifest(tmp_path, out="out"):
    from usdsprite.synthetic import render, write_png_sequence
    from usdsprite.formats.bvh import read_bvh
    from usdsprite.core.rigs import joints15
    from usdsprite.core.skeleton import HUMAN15
    foot = tmp_path / "plates"
    if not foot.exists():
        pts = joints15(read_bvh(MOCAP / "131_01.bvh").resampled(30))[:60]
        frames, truth, _, _ = render(pts, size=(480, 270), seed=2)
        write_png_sequence(frames, foot, 1)
        (tmp_path / "init.json").write_text(json.dumps({"frame": 1, "joints": {
            n: [float(x), float(y)] for n, (x, y) in zip(HUMAN15.names, truth[0])}}))
    shots = []
    for name, bvh in (("sh010", "131_03.bvh"), ("sh020", "01_01.bvh")):
        shots.append(f"""
[[shot]]
name = "{name}"
source = {{ footage = "plates/plate.####.png", init = "init.json" }}
target = {{ bvh = "{MOCAP / bvh}", fps = 12, image_size = [480, 270], first_frame = 1001 }}
output = "{out}/{name}"
render = {{ chunk = 10 }}
""")
    path = tmp_path / f"{out}.toml"
    path.write_text('[defaults]\nrender = { compression = "zip" }\n' + "".join(shots))
    return path


def test_manifest_errors_name_the_shot_and_key(tmp_path, cli):
    path = tmp_path / "bad.toml"
    path.write_text('[[shot]]\nname = "a"\nsource = { stage = "none.usda", colour = 1 }\n'
                    'target = { bvh = "x.bvh" }\noutput = "o"\nspeed = 2\n'
                    '[[shot]]\nname = "b"\nsource = { stage = "s.usda" }\ntarget = {}\noutput = "o"\n'
                    'match = { freeze_penalty = -1 }\n'
                    '[[shot]]\nname = "c"\nsource = { stage = "s.usda", mirror = "no", detail = "feet" }\n'
                    'target = { bvh = "x.bvh" }\noutput = "o3"\n'
                    '[[shot]]\nname = "d"\nsource = { stage = "s.usda", track_chunk = 90 }\n'
                    'target = { bvh = "x.bvh" }\noutput = "o4"\n')
    code, _, err = cli("batch", path)
    assert code == errors.EXIT_CHECK
    for text in ("shot 'a': unknown key 'speed'", "shot 'a': source: unknown key 'colour'",
                 "shot 'a': source.stage: no such file", "shot 'b': target needs exactly one of",
                 "shot 'b': match: bad match settings: freeze_penalty",
                 "shot 'c': source.mirror: must be true or false, got 'no'",
                 "shot 'c': source.detail: unknown skeleton level 'feet'",
                 "shot 'd': source.track_chunk must be a whole number of frames over twice "
                 "source.track_overlap (a whole number, at least 1): got 90 and 48"):
        assert text in err, err
    path.write_text("not = [toml")
    code, _, err = cli("batch", path)
    assert code == errors.EXIT_INPUT and "not valid TOML" in err


@pytest.mark.slow
def test_batch_survives_a_killed_worker_and_matches_a_serial_run(tmp_path, cli, monkeypatch):
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    env = dict(os.environ, DASK_DISTRIBUTED__WORKER__DAEMON="False")
    sched = subprocess.Popen([str(BIN / "dask"), "scheduler", "--host", "127.0.0.1", "--port", str(port),
                              "--no-dashboard"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)
    workers = []
    try:
        time.sleep(2)
        for _ in range(2):
            workers.append(subprocess.Popen([str(BIN / "dask"), "worker", address, "--nthreads", "1",
                                             "--no-dashboard", "--host", "127.0.0.1"],
                                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env))
        time.sleep(3)
        manifest = _manifest(tmp_path, "dist")
        run = subprocess.Popen([str(BIN / "usdsprite"), "batch", str(manifest), "--scheduler", address],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        # kill one worker once the first task has finished
        deadline = time.time() + 120
        while time.time() < deadline and not list((tmp_path / "dist").glob("*/target.usda")):
            time.sleep(0.2)
        workers[0].send_signal(signal.SIGKILL)
        out, err = run.communicate(timeout=600)
        assert run.returncode == 0, out + err
        assert "sh010" in out and "done" in out
    finally:
        for p in workers + [sched]:
            p.kill()
            p.wait()
    serial = _manifest(tmp_path, "serial")
    code, out, err = cli("batch", serial)
    assert code == 0, err
    for shot in ("sh010", "sh020"):
        a, b = tmp_path / "dist" / shot, tmp_path / "serial" / shot
        assert (a / "remap.json").read_bytes() == (b / "remap.json").read_bytes()
        exrs = sorted((a / "exr").glob("*.exr"))
        assert exrs and [p.name for p in exrs] == [p.name for p in sorted((b / "exr").glob("*.exr"))]
        for p in exrs:
            fa, fb = OpenEXR.File(str(p)), OpenEXR.File(str(b / "exr" / p.name))
            assert fa.header()["usdsprite:sourceFrame"] == fb.header()["usdsprite:sourceFrame"]
            ca, cb = fa.channels(), fb.channels()
            assert ca.keys() == cb.keys()
            for name in ca:
                np.testing.assert_array_equal(np.asarray(ca[name].pixels), np.asarray(cb[name].pixels))
        assert not list(a.rglob(".*.exr"))  # nothing partial
        assert 'id="exr-strip"' in (a / "report.html").read_text()  # the rendered frames shown
    # a rerun redoes nothing, and of a finished batch starts no cluster (it took 5 s here)
    import usdsprite.batch

    def no_cluster(*_args, **_kwargs):
        raise AssertionError("a rerun of a finished batch started a cluster")
    with monkeypatch.context() as m:
        m.setattr(usdsprite.batch, "_client", no_cluster)
        code, out, err = cli("batch", serial)
    assert code == 0 and "already complete" not in err, err
    assert "sh010: already complete" in out and "sh020: already complete" in out
    # one frame gone: that shot runs again (its render writes the frame), the other does not
    missing = tmp_path / "serial" / "sh020" / "exr" / "sprite.1005.exr"
    missing.unlink()
    code, out, err = cli("batch", serial)
    assert code == 0, err
    assert "sh010: already complete" in out and "sh020: already complete" not in out
    assert missing.exists() and " done" not in out.split("shot ")[0]  # no progress when piped


@pytest.mark.slow
def test_a_failing_shot_does_not_stop_the_others_and_reruns_redo_nothing(tmp_path, cli):
    manifest = _manifest(tmp_path, "mixed")
    (tmp_path / "bad_init.json").write_text('{"frame": 1, "joints": {"tail": [1, 2]}}')
    manifest.write_text(manifest.read_text() + f"""
[[shot]]
name = "sh030"
source = {{ footage = "plates/plate.####.png", init = "bad_init.json" }}
target = {{ bvh = "{MOCAP / '131_03.bvh'}", fps = 12, image_size = [480, 270] }}
output = "mixed/sh030"
""")
    code, out, err = cli("batch", manifest)
    assert code == errors.EXIT_BATCH, out + err
    table = out[out.index("shot "):]
    assert re.search(r"sh030\s+failed .*unknown joint 'tail'", table), table
    assert re.search(r"sh010\s+done", table) and re.search(r"sh020\s+done", table)
    files = sorted(p for p in (tmp_path / "mixed").rglob("*") if p.is_file())
    stamps = {p: p.stat().st_mtime_ns for p in files}
    code, out, _ = cli("batch", manifest)
    assert code == errors.EXIT_BATCH
    assert {p: p.stat().st_mtime_ns for p in files} == stamps  # nothing redone


def test_outputs_must_be_distinct_folders_inside_the_manifests_folder(tmp_path, cli):
    """Two shots writing into one folder (``out/same`` and ``out/./same/``) would lose one
    result; ``..`` and folders outside the manifest's need saying so."""
    (tmp_path / "s.usda").write_text("#usda 1.0\n")
    (tmp_path / "w.bvh").write_text("")
    shot = 'source = { stage = "s.usda" }\ntarget = { bvh = "w.bvh" }\n'
    path = tmp_path / "shots.toml"
    path.write_text(f'[[shot]]\nname = "a"\n{shot}output = "out/same"\n'
                    f'[[shot]]\nname = "b"\n{shot}output = "out/./same/"\n'
                    f'[[shot]]\nname = "c"\n{shot}output = "out/../../elsewhere"\n'
                    f'[[shot]]\nname = "d"\n{shot}output = "{tmp_path.parent / "outside"}"\n')
    code, _, err = cli("batch", path)
    assert code == errors.EXIT_CHECK
    assert "shot 'b': output 'out/./same/' is the same folder as shot 'a''s" in err
    assert "shot 'c': output 'out/../../elsewhere' climbs out with '..'" in err
    assert "shot 'd': output" in err and "lies outside the manifest's folder" in err
    assert not (tmp_path / "out").exists()
    path.write_text('[defaults]\nallow_outside = true\n'
                    f'[[shot]]\nname = "d"\n{shot}output = "{tmp_path.parent / "outside"}"\n')
    from usdsprite.batch.manifest import load_manifest
    assert load_manifest(path)[0].output == tmp_path.parent / "outside"


@pytest.mark.slow
def test_two_batches_on_one_scheduler_with_the_same_shot_names(tmp_path):
    """Two `usdsprite batch --scheduler` runs at once, both with a shot sh010: each one's is its
    own, outputs in its own folder, made from its own target."""
    port = _free_port()
    env = dict(os.environ, DASK_DISTRIBUTED__WORKER__DAEMON="False")
    sched = subprocess.Popen([str(BIN / "dask"), "scheduler", "--host", "127.0.0.1", "--port", str(port),
                              "--no-dashboard"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)
    workers = [subprocess.Popen([str(BIN / "dask"), "worker", f"tcp://127.0.0.1:{port}", "--nthreads", "1",
                                 "--no-dashboard"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)
               for _ in range(2)]
    try:
        first = _manifest(tmp_path, "one")
        second = tmp_path / "two.toml"
        second.write_text(first.read_text().replace("one/", "two/").replace("131_03.bvh", "131_01.bvh"))
        runs = [subprocess.Popen([str(BIN / "usdsprite"), "batch", str(m), "--scheduler",
                                  f"tcp://127.0.0.1:{port}"], stdout=subprocess.PIPE,
                                 stderr=subprocess.PIPE, text=True) for m in (first, second)]
        outs = [r.communicate(timeout=400) for r in runs]
        assert [r.returncode for r in runs] == [0, 0], outs
    finally:
        for p in workers + [sched]:
            p.terminate()
        for p in workers + [sched]:
            p.wait(timeout=30)
    from usdsprite.formats.remap import read_remap_stage
    from usdsprite.formats.usdskel import read_skeleton_stage
    for name, bvh in (("one", "131_03.bvh"), ("two", "131_01.bvh")):
        remap = read_remap_stage(tmp_path / name / "sh010" / "remap.usda")
        assert remap.target.resolve() == (tmp_path / name / "sh010" / "target.usda").resolve()
        assert read_skeleton_stage(remap.target)[0].origin == f"bvh:{bvh}"
        assert len(list((tmp_path / name / "sh010" / "exr").glob("*.exr"))) == len(remap.target_frames)


def test_the_local_cluster_runs_no_one_elses_code():
    """The batch's own cluster speaks TLS with credentials made for it: a client from another
    process, over plain TCP or TLS without those credentials, cannot submit work."""
    from distributed import Client

    from usdsprite.batch import _client
    client, cluster = _client(None)
    try:
        address = cluster.scheduler_address
        assert address.startswith("tls://127.0.0.1:"), address
        http = client.scheduler_info()["services"].get("dashboard")  # Dask's HTTP server, always
        assert http != 8787  # a free port: a second batch does not collide
        import urllib.error
        import urllib.request
        with urllib.request.urlopen(f"http://127.0.0.1:{http}/health", timeout=5) as r:
            assert r.read() == b"ok"
        with pytest.raises(urllib.error.HTTPError):  # no dashboard, no pages of workers
            urllib.request.urlopen(f"http://127.0.0.1:{http}/status", timeout=5)
        assert client.submit(sum, [1, 2]).result(timeout=30) == 3  # its own client works
        for other in (address.replace("tls://", "tcp://"), address):
            with pytest.raises((OSError, TimeoutError, ValueError, TypeError)):
                Client(other, timeout="3s").submit(os.getcwd).result(timeout=5)
    finally:
        client.close()
        cluster.close()


@pytest.mark.slow
def test_two_local_batches_at_once_print_no_port_warnings(tmp_path):
    manifests = [_manifest(tmp_path / name, "out") for name in ("a", "b")]
    runs = [subprocess.Popen([str(BIN / "usdsprite"), "batch", str(m)], stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True) for m in manifests]
    outs = [r.communicate(timeout=600) for r in runs]
    for run, (out, err) in zip(runs, outs):
        assert run.returncode == 0, out + err
        assert "Port" not in err and "port" not in err and "Warning" not in err, err


@pytest.mark.slow
def test_a_tls_scheduler_with_the_farms_credentials(tmp_path):
    """`batch --scheduler tls://... --tls-ca-file --tls-cert --tls-key` against a real TLS
    scheduler and worker (credentials made here, as a farm's admin would give them)."""
    from distributed.security import Security
    sec = Security.temporary()
    pem = {}
    for key, text in (("ca", sec.tls_ca_file), ("cert", sec.tls_client_cert), ("key", sec.tls_client_key)):
        pem[key] = tmp_path / f"{key}.pem"
        pem[key].write_text(text)
    port = _free_port()
    tls = ["--tls-ca-file", str(pem["ca"]), "--tls-cert", str(pem["cert"]), "--tls-key", str(pem["key"])]
    sched = subprocess.Popen([str(BIN / "dask"), "scheduler", "--host", "127.0.0.1", "--port", str(port),
                              "--protocol", "tls", "--no-dashboard", *tls],
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    address = f"tls://127.0.0.1:{port}"
    worker = subprocess.Popen([str(BIN / "dask"), "worker", address, "--nworkers", "1",
                               "--nthreads", "1", "--no-dashboard", *tls],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        manifest = _manifest(tmp_path, "farm")
        run = subprocess.run([str(BIN / "usdsprite"), "batch", str(manifest), "--scheduler", address,
                              *tls], capture_output=True, text=True, timeout=600)
        assert run.returncode == 0, run.stdout + run.stderr
        assert (tmp_path / "farm" / "sh010" / "remap.usda").exists()
        # without the credentials (shots with work to do: a finished batch contacts no one):
        # one line, exit non-zero
        run = subprocess.run([str(BIN / "usdsprite"), "batch", str(_manifest(tmp_path, "farm2")),
                              "--scheduler", address], capture_output=True, text=True, timeout=120)
        assert run.returncode != 0 and "Traceback" not in run.stderr
        # credentials without a scheduler: a command-line mistake
        run = subprocess.run([str(BIN / "usdsprite"), "batch", str(manifest), *tls],
                             capture_output=True, text=True, timeout=60)
        assert run.returncode == errors.EXIT_USAGE and "--scheduler" in run.stderr
    finally:
        worker.terminate()
        sched.terminate()
        worker.wait(30)
        sched.wait(30)


@pytest.mark.slow
def test_batch_progress_on_a_terminal_only(tmp_path):
    """On a terminal the batch draws a bar naming each task as it finishes; piped, it says
    nothing but what failed and the table."""
    from test_cli import _on_a_terminal
    manifest = _manifest(tmp_path, "tty")
    code, out, terminal = _on_a_terminal([str(BIN / "usdsprite"), "batch", str(manifest)], timeout=600)
    assert code == 0, terminal
    assert "sh010:" in terminal and "done" in terminal  # the bar's text
    assert out.startswith("shot ") and "sh010: " not in out  # stdout: the table only
    piped = subprocess.run([str(BIN / "usdsprite"), "batch", str(manifest)], capture_output=True,
                           text=True, timeout=600)
    assert piped.returncode == 0 and "done" not in piped.stderr
    assert "sh010: already complete" in piped.stdout and "batch" not in piped.stderr


def test_a_failure_is_told_under_its_step_without_the_workers_traceback(tmp_path):
    """A broken init fails the source step (not "match failed"), the match is reported as not
    run, and the worker's own "Compute Failed ... Traceback" block stays off stderr."""
    manifest = _manifest(tmp_path, "broken")
    (tmp_path / "bad_init.json").write_text('{"frame": 1, "joints": {"tail": [1, 2]}}')
    text = manifest.read_text().replace('init = "init.json"', 'init = "bad_init.json"')
    manifest.write_text(text)
    run = subprocess.run([str(BIN / "usdsprite"), "batch", str(manifest)], capture_output=True,
                         text=True, timeout=600)
    assert run.returncode == errors.EXIT_BATCH, run.stdout + run.stderr
    assert re.search(r"sh010: source failed: .*unknown joint 'tail'", run.stdout), run.stdout
    assert "sh010: match not run (source failed)" in run.stdout
    assert re.search(r"sh010\s+failed\s+.*source: ", run.stdout), run.stdout
    assert "Compute Failed" not in run.stderr and "Traceback" not in run.stderr, run.stderr


def test_dasks_pages_only_when_asked():
    import urllib.request

    from usdsprite.batch import _client
    client, cluster = _client(None, dashboard=True)
    try:
        http = client.scheduler_info()["services"]["dashboard"]
        assert http != 8787
        with urllib.request.urlopen(f"http://127.0.0.1:{http}/info/main/workers.html", timeout=10) as r:
            assert r.status == 200  # Dask's pages, as asked
    finally:
        client.close()
        cluster.close()


def test_a_shots_tracking_settings_reach_the_tracker_and_its_stage(tmp_path):
    """``source.model``, ``source.mirror`` and ``source.detail`` are the tracker's settings,
    saved with the stage as `track` saves them."""
    from pxr import Sdf

    from usdsprite.batch.manifest import load_manifest
    from usdsprite.batch.tasks import source_task
    path = _manifest(tmp_path)
    path.write_text(path.read_text().replace('init = "init.json" }',
                                             'init = "init.json", mirror = false, detail = "body+feet" }'))
    shot = load_manifest(path)[0]
    stage = source_task(shot)
    saved = Sdf.Layer.FindOrOpen(stage).customLayerData["usdsprite"]["track"]
    assert saved["mirror"] is False and saved["model"] == "blazepose-full"
    assert saved["detail"] == "body+feet"
    from usdsprite.core.skeleton import level_of
    from usdsprite.formats.usdskel import read_skeleton_stage
    assert level_of(read_skeleton_stage(stage)[0].topology) == "body+feet"
