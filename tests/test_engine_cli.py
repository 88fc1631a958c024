"""The CLI, through subprocesses: exit codes, messages, report.json, concurrent runs on one cache."""
import json
import subprocess
import sys

EXE = [sys.executable, "-m", "nodegraph.cli"]


def write_graph(tmp_path, name="toy", **changes):
    g = {
        "format": "nodegraph", "format_version": 1, "name": name,
        "params": {"k": {"type": "float", "default": 3.0, "doc": "scale factor"}},
        "nodes": {
            "src": {"type": "toy.Source", "params": {"n": 20}},
            "sc": {"type": "toy.Scale", "params": {"factor": {"param": "k"}}, "inputs": {"x": {"from": "src.values"}}},
            "sum": {"type": "toy.Sum", "inputs": {"x": {"from": "sc.y"}}},
            "desc": {"type": "toy.Describe", "inputs": {"flag": {"from": "sign.positive"}}},
            "sign": {"type": "toy.Sign", "inputs": {"x": {"from": "sum.total"}}},
            "file": {"type": "toy.MakeFile", "inputs": {"text": {"from": "desc.text"}}},
        },
        "outputs": {"total": "sum.total", "usd": "file.file"},
    }
    g.update(changes)
    p = tmp_path / f"{name}.json"
    p.write_text(json.dumps(g, indent=2))
    return p


def cli(env, *args, cwd=None, timeout=60):
    return subprocess.run(EXE + [str(a) for a in args], env=env, cwd=cwd, capture_output=True, text=True,
                          timeout=timeout)


def report(out):
    return json.loads((out / "report.json").read_text())


def test_validate_ok_and_errors(tmp_path, cli_env):
    p = write_graph(tmp_path)
    r = cli(cli_env, "validate", p)
    assert r.returncode == 0, r.stderr
    g = json.loads(p.read_text())
    g["nodes"]["sc"]["params"]["factr"] = 1.0
    g["nodes"]["sum"]["inputs"]["x"] = {"from": "sc.yy"}
    p.write_text(json.dumps(g))
    r = cli(cli_env, "validate", p)
    assert r.returncode == 2
    assert "node 'sc'" in r.stderr and "/nodes/sc/params/factr" in r.stderr and "did you mean 'factor'" in r.stderr
    assert "node 'sum'" in r.stderr and "/nodes/sum/inputs/x/from" in r.stderr
    assert "Traceback" not in r.stderr
    r = cli(cli_env, "validate", p, "--json")
    assert r.returncode == 2 and len(json.loads(r.stdout)["errors"]) == 2


def test_malformed_json_exit_2(tmp_path, cli_env):
    p = tmp_path / "bad.json"
    p.write_text('{"format": "nodegraph",\n "name": }')
    r = cli(cli_env, "run", p)
    assert r.returncode == 2 and "line 2, column" in r.stderr and "Traceback" not in r.stderr


def test_run_rerun_set_plan_and_usd(tmp_path, cli_env):
    p = write_graph(tmp_path)
    out = tmp_path / "out"
    r = cli(cli_env, "run", p, "--out", out, "--usd", tmp_path / "model.usda")
    assert r.returncode == 0, r.stderr
    assert "sc  toy.Scale  miss" in r.stderr
    assert set(n["cache"] for n in report(out)["nodes"].values()) == {"miss"}
    assert (tmp_path / "model.usda").read_text().startswith("#usda 1.0")
    assert (out / "hello.usda").exists() and (out / "total.json").exists() and (out / "report.md").exists()
    r = cli(cli_env, "plan", p, "--set", "sc.factor=-1")
    assert r.returncode == 0, r.stderr
    rows = {line.split()[0]: line for line in r.stdout.splitlines()}
    assert "cached" in rows["src"] and "compute" in rows["sc"]
    r = cli(cli_env, "run", p, "--out", out, "--set", "sc.factor=-1", "--quiet")
    assert r.returncode == 0 and r.stderr == ""
    c = {n: v["cache"] for n, v in report(out)["nodes"].items()}
    assert c == {"src": "hit", "sc": "miss", "sum": "miss", "sign": "miss", "desc": "miss", "file": "miss"}
    assert report(out)["overrides"] == {"sc.factor": -1}
    r = cli(cli_env, "run", p, "--out", out, "--set", "k=3.0", "--target", "total")
    assert r.returncode == 0, r.stderr
    assert set(report(out)["nodes"]) == {"src", "sc", "sum"}
    assert {n["cache"] for n in report(out)["nodes"].values()} == {"hit"}
    # unknown --set name: error with suggestion, exit 2
    r = cli(cli_env, "run", p, "--out", out, "--set", "kk=1")
    assert r.returncode == 2 and "did you mean 'k'" in r.stderr


def test_usd_missing_is_a_clear_error(tmp_path, cli_env):
    p = write_graph(tmp_path)
    r = cli(cli_env, "run", p, "--out", tmp_path / "o", "--target", "total", "--usd", tmp_path / "x.usda")
    assert r.returncode == 2 and "no USD file output" in r.stderr


def test_usd_extension_must_match_the_layer_format(tmp_path, cli_env):
    p = write_graph(tmp_path)  # its File output is hello.usda (text)
    r = cli(cli_env, "run", p, "--out", tmp_path / "o", "--usd", tmp_path / "x.usdc")
    assert r.returncode == 2 and "mislabelled as .usdc" in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "x.usdc").exists()
    r = cli(cli_env, "run", p, "--out", tmp_path / "o", "--usd", tmp_path / "x.usd", "-q")
    assert r.returncode == 0 and (tmp_path / "x.usd").read_text().startswith("#usda 1.0")


def test_default_out_dir(tmp_path, cli_env):
    p = write_graph(tmp_path, name="dflt")
    r = cli(cli_env, "run", p, "-q", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "out" / "dflt" / "report.json").exists()


def test_failed_run_keeps_earlier_outputs(tmp_path, cli_env):
    p = write_graph(tmp_path)
    out = tmp_path / "out"
    assert cli(cli_env, "run", p, "--out", out, "-q").returncode == 0
    before = (out / "report.json").read_text()
    g = json.loads(p.read_text())
    g["nodes"]["boom"] = {"type": "toy.Fail", "params": {"how": "bug"}, "inputs": {"x": {"from": "sc.y"}}}
    g["outputs"]["boom"] = "boom.y"
    p.write_text(json.dumps(g))
    r = cli(cli_env, "run", p, "--out", out)
    assert r.returncode == 1
    assert "internal error in node 'boom' (toy.Fail)" in r.stderr and "traceback is in" in r.stderr
    assert "Traceback" not in r.stderr
    assert (out / "report.json").read_text() == before and (out / "total.json").exists()
    failed = json.loads((out / "report.failed.json").read_text())
    assert failed["status"] == "failed" and failed["error"]["node"] == "boom"
    r = cli(cli_env, "--debug", "run", p, "--out", out)
    assert r.returncode == 1 and "ZeroDivisionError" in r.stderr and "Traceback" in r.stderr
    g["nodes"]["boom"]["params"]["how"] = "node_error"
    p.write_text(json.dumps(g))
    r = cli(cli_env, "run", p, "--out", out)
    assert r.returncode == 3 and "node 'boom'" in r.stderr and "/nodes/boom/params/how" in r.stderr
    assert "Traceback" not in r.stderr


def test_nodes_catalogue(tmp_path, cli_env):
    r = cli(cli_env, "nodes", "--json")
    assert r.returncode == 0
    types = {d["type"]: d for d in json.loads(r.stdout)}
    assert "toy.Scale" in types and "BoundaryInput" in types
    r = cli(cli_env, "nodes", "toy.Scale")
    assert r.returncode == 0 and "factor: float, default 2.0" in r.stdout and "x: array" in r.stdout
    r = cli(cli_env, "nodes", "toy.Scal")
    assert r.returncode == 2 and "toy.Scale" in r.stderr


def test_cache_info_and_clear(tmp_path, cli_env):
    p = write_graph(tmp_path)
    assert cli(cli_env, "run", p, "--out", tmp_path / "o", "-q").returncode == 0
    info = json.loads(cli(cli_env, "cache", "info", "--json").stdout)
    assert info["entries"] == 6 and info["path"] == cli_env["NODEGRAPH_CACHE_DIR"]
    r = cli(cli_env, "cache", "clear")
    assert r.returncode == 0
    assert json.loads(cli(cli_env, "cache", "info", "--json").stdout)["entries"] == 0


def test_corrupted_cache_file_warns_and_recomputes(tmp_path, cli_env):
    p = write_graph(tmp_path)
    out = tmp_path / "out"
    assert cli(cli_env, "run", p, "--out", out, "-q").returncode == 0
    key = report(out)["nodes"]["sum"]["key"]
    entry = tmp_path / "cache" / "entries" / key[:2] / f"{key}.json"
    entry.write_text(entry.read_text()[:-30])
    r = cli(cli_env, "run", p, "--out", out)
    assert r.returncode == 0 and "warning: cache entry" in r.stderr and "recomputing node 'sum'" in r.stderr
    assert report(out)["nodes"]["sum"]["cache"] == "miss"


def test_concurrent_runs_share_one_cache(tmp_path, cli_env):
    p = write_graph(tmp_path)
    g = json.loads(p.read_text())
    g["nodes"]["src"]["params"]["sleep"] = 0.3
    g["nodes"]["sc"]["params"]["sleep"] = 0.3
    p.write_text(json.dumps(g))
    procs = [subprocess.Popen(EXE + ["run", str(p), "--out", str(tmp_path / f"out{i}"), "-q"], env=cli_env,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for i in range(3)]
    for pr in procs:
        _, err = pr.communicate(timeout=60)
        assert pr.returncode == 0, err
        assert "warning" not in err
    totals = {(tmp_path / f"out{i}" / "total.json").read_text() for i in range(3)}
    assert len(totals) == 1
    r = cli(cli_env, "run", p, "--out", tmp_path / "out9")
    assert r.returncode == 0 and "warning" not in r.stderr
    assert {n["cache"] for n in report(tmp_path / "out9")["nodes"].values()} == {"hit"}
    # and two runs writing the same output folder at once both succeed, leaving a complete folder
    procs = [subprocess.Popen(EXE + ["run", str(p), "--out", str(tmp_path / "same"), "-q"], env=cli_env,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for i in range(2)]
    for pr in procs:
        _, err = pr.communicate(timeout=60)
        assert pr.returncode == 0, err
    assert (tmp_path / "same" / "report.json").exists() and (tmp_path / "same" / "total.json").exists()


def test_view_calls_viewer_show(tmp_path, cli_env):
    fake = tmp_path / "fakeviewer" / "viewer"
    fake.mkdir(parents=True)
    (fake / "__init__.py").write_text(
        "import json\n"
        "def show(value, type_name, title=None, screenshot=None, html=None):\n"
        "    open(screenshot, 'w').write(json.dumps({'type': type_name, 'title': title, 'n': len(value)}))\n"
        "    return [screenshot]\n")
    env = dict(cli_env, PYTHONPATH=str(tmp_path / "fakeviewer"))
    p = write_graph(tmp_path)
    shot = tmp_path / "shot.png"
    r = cli(env, "view", p, "--screenshot", shot, "-q", cwd=tmp_path)  # cwd: not the repo's own viewer/
    assert r.returncode == 0, r.stderr
    assert json.loads(shot.read_text()) == {"type": "array", "title": "toy: sc.y", "n": 20}
    r = cli(env, "view", p, "--node", "nope", cwd=tmp_path)
    assert r.returncode == 2 and "no such node" in r.stderr
    # a machine without a display (the viewer's NoDisplayError) is the user's situation, not a bug
    (fake / "__init__.py").write_text(
        "class NoDisplayError(RuntimeError):\n    pass\n"
        "def show(value, type_name, title=None, screenshot=None, html=None):\n"
        "    raise NoDisplayError('no display; use --screenshot')\n")
    r = cli(env, "view", p, "-q", cwd=tmp_path)
    assert r.returncode == 2 and "no display; use --screenshot" in r.stderr and "internal error" not in r.stderr
