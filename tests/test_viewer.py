"""`viewsel view`: the run's scene in a viser server, the robot following the state slider, one op shown at a time;
bad folders are one line; the command serves and stops on Ctrl-C."""

import signal
import socket
import subprocess
import sys
import time
import urllib.request

import numpy as np
import pytest

from conftest import interruptible


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def server():
    import viser

    s = viser.ViserServer(host="127.0.0.1", port=_free_port(), verbose=False)
    yield s
    s.stop()


def test_the_viewer_holds_the_site_the_ops_and_follows_the_state(small_run, server):
    from viewsel.tools import viewer
    from viewsel.bim.scene import load_scene
    from viewsel.records.arrays import Trajectory

    v = viewer.build(server, small_run.run_dir)
    scene = load_scene(small_run.run_dir)
    assert sorted(v.nodes["site"]) == sorted(f"/site/{o.layer}/{o.name}" for o in scene.objects)
    assert v.ops == ["01_pick_T1", "02_place_T1"] and v.op == "01_pick_T1"
    place = v.nodes["02_place_T1"]
    tr = Trajectory.load(small_run.run_dir / "ops" / "02_place_T1" / "trajectory.npz")
    assert sum(n.startswith("/ops/02_place_T1/robot/") for n in place) == tr.L
    assert {"/ops/02_place_T1/cameras/sr1", "/ops/02_place_T1/cameras/sr2", "/ops/02_place_T1/element_path",
            "/ops/02_place_T1/envelope"} <= set(place)
    v.show_op("02_place_T1")
    handles = v._handles["02_place_T1"]
    assert all(h.visible for h in handles.values())
    assert not any(h.visible for h in v._handles["01_pick_T1"].values())
    element = handles[f"box{int(tr.object_index)}"]
    for i in (0, tr.K // 2, tr.K - 1):
        v.show_state(i)
        assert np.allclose(element.position, tr.object2world[i, :3, 3], atol=1e-6)  # the element's box moves
    v.show_state(10 ** 6)
    assert v.state == tr.K - 1
    with pytest.raises(Exception, match="no op 'nope'"):
        v.show_op("nope")


def test_a_folder_that_is_no_run_is_one_line(tmp_path, cli_runner, cli_app):
    res = cli_runner.invoke(cli_app, ["view", str(tmp_path)])
    assert res.exit_code == 2 and "not a run folder (no bim/scene.json)" in res.output
    assert "Traceback" not in res.output


def test_view_serves_the_page_and_stops_on_ctrl_c(small_run):
    port = _free_port()
    proc = subprocess.Popen([sys.executable, "-c", "from viewsel.cli.main import main; main()", "view",
                             str(small_run.run_dir), "--port", str(port)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, preexec_fn=interruptible)
    try:
        line = proc.stdout.readline()
        assert f"open http://127.0.0.1:{port}" in line, (line, proc.stderr.read() if proc.poll() else "")
        deadline = time.time() + 30
        while True:
            try:
                page = urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=5).read()
                break
            except OSError:
                assert time.time() < deadline
                time.sleep(0.2)
        assert b"<html" in page.lower()
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            out, err = proc.communicate(timeout=30)
        except subprocess.TimeoutExpired:
            proc.kill()  # no server left behind
            raise AssertionError("Ctrl-C did not stop the viewer within 30 s") from None
    assert proc.returncode == 0, err[-2000:]
