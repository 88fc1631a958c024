"""The output folder and --usd never destroy files nodegraph did not write."""
import json
import os
import subprocess

import pytest
from conftest import NODEGRAPH_EXE

import nodegraph
from nodegraph.errors import UserError
from nodegraph.report import MARKER


def graph():
    return {"format": "nodegraph", "format_version": 1, "name": "toy",
            "nodes": {"src": {"type": "toy.Source", "params": {"n": 5}},
                      "sum": {"type": "toy.Sum", "inputs": {"x": {"from": "src.values"}}}},
            "outputs": {"total": "sum.total"}}


def run(tmp_path, reg, out, **kw):
    return nodegraph.run(graph(), registry=reg, cache_dir=tmp_path / "cache", out_dir=out, **kw)


def test_new_then_owned_folder_is_replaced(tmp_path, toy_registry):
    out = tmp_path / "out"
    run(tmp_path, toy_registry, out)
    marker = json.loads((out / MARKER).read_text())
    assert marker["format"] == "nodegraph-output" and "total.json" in marker["files"]
    run(tmp_path, toy_registry, out)  # owned: replaced without --force
    assert json.loads((out / "total.json").read_text()) == 10.0


def test_foreign_folder_refused_and_untouched(tmp_path, toy_registry):
    out = tmp_path / "mine"
    (out / "sub").mkdir(parents=True)
    (out / "thesis.tex").write_text("years of work")
    (out / "sub" / "data.csv").write_text("1,2")
    with pytest.raises(UserError, match="not written by nodegraph") as e:
        run(tmp_path, toy_registry, out)
    assert e.value.exit_code == 2
    assert (out / "thesis.tex").read_text() == "years of work" and (out / "sub" / "data.csv").exists()
    assert sorted(os.listdir(out)) == ["sub", "thesis.tex"]


def test_force_replaces_only_own_files(tmp_path, toy_registry):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "thesis.tex").write_text("years of work")
    (out / "total.json").write_text("user's")  # a name nodegraph writes: replaced under --force
    run(tmp_path, toy_registry, out, force=True)
    assert (out / "thesis.tex").read_text() == "years of work"
    assert json.loads((out / "total.json").read_text()) == 10.0
    assert (out / "report.json").exists() and (out / MARKER).exists()
    # a later forced run removes nodegraph's files it no longer writes, never the user's
    nodegraph.run(graph(), registry=toy_registry, cache_dir=tmp_path / "cache", out_dir=out, force=True,
                  targets=["src.count"])
    assert not (out / "total.json").exists() and (out / "src.count.json").exists()
    assert (out / "thesis.tex").read_text() == "years of work"


def test_user_file_added_to_owned_folder_is_kept(tmp_path, toy_registry):
    out = tmp_path / "out"
    run(tmp_path, toy_registry, out)
    (out / "notes.txt").write_text("keep me")
    with pytest.raises(UserError, match="did not write"):
        run(tmp_path, toy_registry, out)
    run(tmp_path, toy_registry, out, force=True)
    assert (out / "notes.txt").read_text() == "keep me"


def test_out_dot_and_out_file_refused(tmp_path, toy_registry, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "keep.txt").write_text("x")
    for bad in (".", "..", str(tmp_path)):
        with pytest.raises(UserError, match="working folder"):
            run(tmp_path, toy_registry, bad, force=True)
    f = tmp_path / "afile"
    f.write_text("data")
    with pytest.raises(UserError, match="existing file"):
        run(tmp_path, toy_registry, f, force=True)
    assert f.read_text() == "data" and (tmp_path / "keep.txt").exists()


def test_stale_staging_of_dead_run_cleaned(tmp_path, toy_registry):
    out = tmp_path / "out"
    dead = subprocess.Popen(["true"])
    dead.wait()
    stale = tmp_path / f".out.staging-{dead.pid}-123"
    stale.mkdir()
    (stale / "x").write_text("half")
    run(tmp_path, toy_registry, out)
    assert not stale.exists()


def test_cli_out_refusals_exit_2(tmp_path, cli_env):
    g = tmp_path / "g.json"
    g.write_text(json.dumps(graph()))
    (tmp_path / "keep.txt").write_text("x")
    r = subprocess.run(NODEGRAPH_EXE + ["run", str(g), "--out", "."], cwd=tmp_path, env=cli_env,
                       capture_output=True, text=True)
    assert r.returncode == 2 and "working folder" in r.stderr and "Traceback" not in r.stderr
    assert (tmp_path / "keep.txt").exists()
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "a.txt").write_text("a")
    r = subprocess.run(NODEGRAPH_EXE + ["run", str(g), "--out", str(mine)], cwd=tmp_path, env=cli_env,
                       capture_output=True, text=True)
    assert r.returncode == 2 and "--force" in r.stderr
    r = subprocess.run(NODEGRAPH_EXE + ["run", str(g), "--out", str(mine), "--force", "-q"], cwd=tmp_path,
                       env=cli_env, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert (mine / "a.txt").read_text() == "a" and (mine / "total.json").exists()


def test_usd_at_folder_refused_without_temp(tmp_path, cli_env):
    g = tmp_path / "g.json"
    g.write_text(json.dumps(graph()))
    d = tmp_path / "scene"
    d.mkdir()
    r = subprocess.run(NODEGRAPH_EXE + ["run", str(g), "--out", str(tmp_path / "o"), "--usd", str(d)],
                       cwd=tmp_path, env=cli_env, capture_output=True, text=True)
    assert r.returncode == 2 and "is a folder" in r.stderr
    assert os.listdir(d) == [] and not [p for p in os.listdir(tmp_path) if ".tmp-" in p]


def test_folder_written_before_markers_existed_counts_as_owned(tmp_path, toy_registry):
    out = tmp_path / "out"
    run(tmp_path, toy_registry, out)
    (out / MARKER).unlink()  # as an older nodegraph left it: report.json lists the files
    run(tmp_path, toy_registry, out)
    assert (out / MARKER).exists()
    (out / MARKER).unlink()
    (out / "mine.txt").write_text("x")
    with pytest.raises(UserError, match="did not write \\(mine.txt\\)"):
        run(tmp_path, toy_registry, out)
