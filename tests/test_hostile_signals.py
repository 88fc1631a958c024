"""SIGTERM stops a run within a second or two, like SIGINT, and leaves outputs and cache consistent."""
import json
import os
import signal
import subprocess
import sys
import time

from conftest import NODEGRAPH_EXE

HOG = '''
from nodegraph.node import Node, Output


class Hog(Node):
    type_id = "test.Hog"
    outputs = {"v": Output("int")}

    def run(self, ctx):
        sum(range(10 ** 13))  # one C call holding the GIL that never looks at signals (like a factorization)
        return {"v": 1}, {}
'''


def _leftovers(*dirs):
    out = []
    for d in dirs:
        for _root, ds, fs in os.walk(d):
            out += [n for n in ds + fs if ".tmp-" in n or ".staging-" in n]
    return out


def _start(args, env, cwd):
    p = subprocess.Popen(NODEGRAPH_EXE + args, env=env, cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         text=True)
    return p


def _wait_for(path, p, timeout=60):
    t = time.monotonic() + timeout
    while not path.exists() and time.monotonic() < t and p.poll() is None:
        time.sleep(0.05)


def test_sigterm_stops_a_sleeping_node(tmp_path, cli_env):
    g = {"format": "nodegraph", "format_version": 1, "name": "slow",
         "nodes": {"s": {"type": "toy.Source", "params": {"n": 3, "sleep": 0.0}}}, "outputs": {"v": "s.values"}}
    gp = tmp_path / "g.json"
    gp.write_text(json.dumps(g))
    out = tmp_path / "out"
    subprocess.run(NODEGRAPH_EXE + ["run", str(gp), "--out", str(out), "-q"], env=cli_env, check=True)
    before = sorted(os.listdir(out))
    g["nodes"]["s"]["params"]["sleep"] = 60.0
    gp.write_text(json.dumps(g))
    p = _start(["run", str(gp), "--out", str(out)], cli_env, tmp_path)
    t = time.monotonic() + 60
    line = ""
    while "miss ..." not in line and time.monotonic() < t:  # the node has started
        line = p.stderr.readline()
    p.send_signal(signal.SIGTERM)
    rc = p.wait(timeout=30)  # the node sleeps 60 s: only the handler can end it before
    assert rc == 143
    assert "terminated" in p.stderr.read()
    assert sorted(os.listdir(out)) == before  # the previous outputs, whole
    assert not _leftovers(tmp_path)


def test_sigterm_while_c_code_holds_the_gil_is_enforced_by_the_watchdog(tmp_path, cli_env):
    (tmp_path / "hogmod.py").write_text(HOG)
    env = dict(cli_env, NODEGRAPH_MODULES="hogmod", NODEGRAPH_TERM_GRACE_S="1",
               PYTHONPATH=os.pathsep.join([str(tmp_path), *sys.path]))
    gp = tmp_path / "g.json"
    gp.write_text(json.dumps({"format": "nodegraph", "format_version": 1, "name": "hog",
                              "nodes": {"h": {"type": "test.Hog"}}, "outputs": {"v": "h.v"}}))
    p = _start(["run", str(gp), "--out", str(tmp_path / "out")], env, tmp_path)
    t = time.monotonic() + 60
    line = ""
    while "miss ..." not in line and time.monotonic() < t:
        line = p.stderr.readline()
    time.sleep(0.5)
    p.send_signal(signal.SIGTERM)
    rc = p.wait(timeout=30)  # the sum would take hours: only the watchdog's SIGKILL ends it
    assert rc == -signal.SIGKILL
    assert not _leftovers(tmp_path) and not (tmp_path / "out").exists()
