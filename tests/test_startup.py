"""What a new user meets before the session starts: a busy port is named with a --port that works,
and the collision kernels are loaded before the page is up (not at the first assist update)."""

import json
import re
import socket
import subprocess
import sys

import pytest

from teleop_drake.cli import main
from teleop_drake.errors import UsageError
from teleop_drake.run import port_is_free, session_port, start_meshcat
from teleop_drake.scenario import load_scenario


def free_session(count: int) -> int:
    """A port P with P to P + count - 1 free (and a few after, for the suggestion)."""
    for p in range(17000, 60000, 16):
        if all(port_is_free("localhost", p + k) for k in range(count + 4)):
            return p
    raise AssertionError("no free ports")


@pytest.fixture
def occupy():
    """occupy(port): a server socket listening on localhost:port until the test ends."""
    sockets = []

    def listen(port: int) -> None:
        s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        s.bind(("localhost", port))
        s.listen()
        sockets.append(s)

    yield listen
    for s in sockets:
        s.close()


@pytest.mark.parametrize("views, offset, what", [
    ("two", 1, "the wrist view (Meshcat, --port + 1)"),
    ("two", 2, "the two-view page (--port + 2)"),
    ("one", 0, "the workspace view (Meshcat)"),
    ("one", 2, "the operator's page (--port + 2)"),
])
def test_a_busy_port_is_named_with_a_port_that_works(occupy, capsys, views, offset, what):
    """`--views two --port P` with P+1 taken: the error names P+1 and what wanted it, and the
    --port it suggests has all of its session's ports free (P+1 itself would not help). Checked
    before the clutter settles: the run stops at once."""
    port = free_session(3)
    occupy(port + offset)
    assert main(["run", "--views", views, "--port", str(port), "--input", "scripted"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert f"port {port + offset}, which {what} needs, is busy" in err
    suggested = int(err.split("pass --port ")[1].split(" ")[0])
    needed = range(3) if views == "two" else (0, 2)
    assert suggested != port and port + offset not in [suggested + k for k in needed]
    assert all(port_is_free("localhost", suggested + k) for k in needed)
    assert f"listens on {'P, P+1 and P+2' if views == 'two' else 'P and P+2'}; all must be free" in err


def test_the_questionnaire_port_is_checked_too(occupy, capsys):
    """A study session also serves its questionnaires on --port + 3."""
    port = free_session(4)
    occupy(port + 3)
    assert main(["study", "--participant", "1", "--input", "scripted", "--views", "one",
                 "--port", str(port)]) == 2
    assert re.search(rf"error: port {port + 3}, which the questionnaire page .* needs, is busy.*"
                     r"listens on P, P\+2 and P\+3;", capsys.readouterr().err)
    assert session_port(load_scenario("default"), port, "one") == port  # without questionnaires


def test_a_port_without_room_for_the_session_is_refused():
    with pytest.raises(UsageError, match=r"--port must be in \[1024, 65533\] .*P, P\+1 and P\+2"):
        session_port(load_scenario("default"), 65534, "two")


def test_meshcat_on_a_port_taken_since_the_check_names_it(occupy):
    """A port taken between the check and Meshcat's start still gets the one-line error."""
    port = free_session(2)
    occupy(port)
    with pytest.raises(UsageError, match=rf"port {port}, which the wrist view needs, is busy.*"
                                         rf"pass --port {port + 1}"):
        start_meshcat("localhost", port, what="the wrist view")


LOADED = """
import json, numpy as np, warp as wp
wp.config.quiet = True
from teleop_drake.assist.candidates import make_pattern
from teleop_drake.assist.collision import warp_filter
from teleop_drake.assist.collision.hand import panda_hand_boxes
from teleop_drake.assist.collision.types import Boxes, CandidatePoses

module = wp.get_module(warp_filter.__name__)
f = warp_filter.WarpCollisionFilter("cpu")
before = [e.device.alias for e in module.execs.values()]
f.load_kernels()
loaded = dict(module.execs)
f.set_scene(Boxes(np.array([[0.5, 0.0, 0.05]]), np.eye(3)[None], np.full((1, 3), 0.05), np.array([0])))
hand = panda_hand_boxes(0.04)
f.collides(CandidatePoses(np.repeat(np.eye(3)[None], 3, 0), np.array([[0.5, 0, 0.1], [0, 0, 1], [1, 1, 1]])),
           hand)
f.collides_pattern(np.eye(3), np.array([0.5, 0.0, 0.12]), make_pattern(), hand)
print(json.dumps({"before": before, "after": [e.device.alias for e in loaded.values()],
                  "unchanged": module.execs == loaded}))
"""


def test_loading_the_kernels_leaves_nothing_for_the_first_calls_to_compile():
    """In a fresh process (nothing loaded yet), `load_kernels` loads the filter's module on its
    device, and the first `collides` and `collides_pattern` calls load nothing more."""
    done = subprocess.run([sys.executable, "-c", LOADED], capture_output=True, text=True, check=True)
    state = json.loads(done.stdout.strip().splitlines()[-1])
    assert state == {"before": [], "after": ["cpu"], "unchanged": True}


def test_cuda_without_a_gpu_is_a_usage_error(capsys):
    import warp as wp

    if wp.get_cuda_device_count() > 0:
        pytest.skip("this machine has a CUDA device")
    assert main(["run", "--headless", "--duration", "0.05", "--device", "cuda",
                 "--input", "scripted"]) == 2
    err = capsys.readouterr().err
    assert "needs a CUDA GPU" in err and "--device cpu" in err and "Traceback" not in err


@pytest.mark.slow
@pytest.mark.integration
def test_an_interactive_run_loads_the_kernels_before_the_page_is_up(settled_blocks_config1,
                                                                    monkeypatch, capsys):
    """The terminal says the kernels are being compiled, and they are loaded (see the test above)
    before the diagram, whose first assist update would otherwise compile them, is built and
    before the page's address is printed."""
    import teleop_drake.diagram
    import teleop_drake.run
    from teleop_drake.assist.collision.warp_filter import WarpCollisionFilter

    calls = []

    def spy(owner, name):
        real = getattr(owner, name)

        def called(*args, **kwargs):
            calls.append(name)
            return real(*args, **kwargs)
        monkeypatch.setattr(owner, name, called)

    monkeypatch.setattr(teleop_drake.diagram, "make_blocks",
                        lambda scenario, config, seed=None: settled_blocks_config1)
    spy(WarpCollisionFilter, "load_kernels")
    spy(teleop_drake.diagram, "build_teleop")
    spy(teleop_drake.run, "announce")
    port = free_session(1)
    assert main(["run", "--input", "scripted", "--device", "cpu", "--condition", "exp",
                 "--port", str(port), "--duration", "0.2"]) == 0
    err = capsys.readouterr().err
    assert calls == ["load_kernels", "build_teleop", "announce"]
    compiling = err.index("compiling the collision kernels (first run only)…")
    assert compiling < err.index(f"Meshcat at http://localhost:{port}")
