"""Configs written by an attacker or by accident: nothing from a config reaches a generated peer
script except numbers and escaped strings, names cannot leave runs/, YAML cannot blow up, and
every refusal is one line naming the key or the file."""
from __future__ import annotations

import dataclasses

import pytest

from granular import cli, driver
from granular.config import ConfigError, load_config
from granular.config.loader import MAX_EXPANDED_NODES
from granular.peers import liggghts, yade
from granular.peers.scene import peer_scene

PEERS = {"liggghts": liggghts, "yade": yade}


def ball_config(**changes):
    config = dict(dim=3, name="ball",
                  materials=[dict(name="default", youngs_modulus=5e6)],
                  bodies=[dict(kind="single", position=[0.0, 0.0, 0.0052], radius=0.005)],
                  container=dict(kind="floor", lower=[0.0, 0.0, 0.0]),
                  run=dict(step_size=0.001, duration=0.002),
                  output=dict(frame_interval=0.001, vtk=False, plots=False))
    config.update(changes)
    return config


def one_line_error(capsys, argv) -> str:
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    return err


# ---- code execution through generated scripts ------------------------------------------------
@pytest.mark.parametrize("peer", ["liggghts", "yade"])
def test_a_name_cannot_add_statements_to_a_peer_script(peer, tmp_path):
    """The attack of issue 16: a newline in `name` (and, for YADE's labels, in a material
    name) ended the comment line and ran the rest. The config refuses such a name; a
    PeerScene built in Python with one still exports a script that runs as the scene only."""
    module = PEERS[peer]
    if module.executable() is None:
        pytest.skip(f"{peer} not installed: {module.INSTALL}")
    proof = tmp_path / "pwned"
    payload = {"yade": f"demo\nopen({str(proof)!r}, 'w').write('x')\n#",
               "liggghts": f"demo\nshell touch {proof}\n#"}[peer]
    with pytest.raises(ConfigError, match="^name: "):
        load_config(ball_config(name=payload))
    scene = peer_scene(load_config(ball_config()))
    scene = dataclasses.replace(scene, name=payload)
    for material in scene.materials:
        material.name = f"m')))\nopen({str(proof)!r}, 'w').write('x')\n#"
    done = module.run(scene, tmp_path / "work", timeout=120)
    assert done.steps == scene.total_steps
    assert not proof.exists()


def test_yade_runs_without_its_tcp_servers(tmp_path):
    """Run by `yade`, YADE opens a Python console on a TCP port and prints its auth cookie,
    which landed in the saved stdout.txt; the runner loads the launcher as a library."""
    if yade.executable() is None:
        pytest.skip(f"yade not installed: {yade.INSTALL}")
    scene = peer_scene(load_config(ball_config()))
    done = yade.run(scene, tmp_path, timeout=120)
    saved = (tmp_path / "stdout.txt").read_text()
    assert done.steps == scene.total_steps
    assert "auth cookie" not in saved and "TCP python prompt" not in saved, saved


# ---- path traversal ---------------------------------------------------------------------------
@pytest.mark.parametrize("name", ["../../../x", "/abs/path", "a/b", "..", "x" * 101,
                                  "caf\u00e9", "a b"])
def test_a_name_that_is_not_a_slug_is_refused(name):
    with pytest.raises(ConfigError, match="^name: .*letters, digits, - and _"):
        load_config(ball_config(name=name))


def test_the_default_name_is_the_file_name_as_a_slug(tmp_path):
    import yaml
    config = ball_config()
    del config["name"]
    path = tmp_path / "../ my scene (v2).yaml"
    path.write_text(yaml.safe_dump(config))
    loaded = load_config(path)
    assert loaded["name"] == "_my_scene__v2_"
    directory = driver.default_run_directory(loaded)
    assert directory.parent.name == "runs" and ".." not in directory.parts


# ---- YAML bombs -------------------------------------------------------------------------------
LAUGHS = "\n".join(["dim: 2", 'a0: &a0 ["lol","lol","lol","lol","lol","lol","lol","lol","lol"]']
                   + [f"a{k}: &a{k} [" + ",".join([f"*a{k - 1}"] * 9) + "]" for k in range(1, 9)])


@pytest.mark.parametrize("where", ["file", "--set"])
def test_a_billion_laughs_is_refused_before_it_expands(where, tmp_path, capsys, monkeypatch):
    """9^9 = 3.9e8 values under run.step_size: before, the error message repr()ed the
    expanded value (72 s, 3.5 GB, then a MemoryError traceback)."""
    monkeypatch.chdir(tmp_path)
    path = tmp_path / "bomb.yaml"
    if where == "file":
        path.write_text(LAUGHS + "\nrun: {step_size: *a8, duration: 1}\n")
        argv = ["run", str(path)]
    else:
        path.write_text("dim: 2\nbodies: [{kind: single, position: [0, 0], radius: 1}]\n"
                        "run: {step_size: 0.1, duration: 1}\n")
        value = "[" + ", ".join(f"&a{k} [" + ", ".join([f"*a{k - 1}" if k else "1"] * 9) + "]"
                                for k in range(9)) + "]"
        argv = ["run", str(path), "--set", f"run.step_size={value}"]
    err = one_line_error(capsys, argv)
    assert f"more than {MAX_EXPANDED_NODES} values" in err and len(err) < 300
    assert not (tmp_path / "runs").exists()


def test_a_recursive_anchor_is_refused(tmp_path, capsys):
    path = tmp_path / "loop.yaml"
    path.write_text("dim: 2\nrun: &r {step_size: 0.1, duration: 1, domain: *r}\n")
    assert "refers to itself" in one_line_error(capsys, ["run", str(path)])


def test_a_huge_value_is_shown_cut_short(capsys, tmp_path):
    path = tmp_path / "long.yaml"
    path.write_text("dim: 2\nbodies: [{kind: single, position: [0, 0], radius: 1}]\n"
                    f"run: {{step_size: {list(range(5000))}, duration: 1}}\n")
    err = one_line_error(capsys, ["run", str(path)])
    assert err.startswith("granular: run.step_size: got [0, 1, 2, 3, 4, 5, ...]") and len(err) < 200


# ---- other refusals that name the key or the file ---------------------------------------------
def test_a_duplicate_key_is_refused_naming_both_lines(tmp_path, capsys):
    path = tmp_path / "dup.yaml"
    path.write_text("dim: 2\nrun:\n  step_size: 0.1\n  duration: 1\n  step_size: 0.2\n")
    err = one_line_error(capsys, ["run", str(path)])
    assert str(path) in err and "line 5" in err and "duplicate key 'step_size'" in err \
        and "first at line 3" in err


def test_a_binary_config_names_the_file(tmp_path, capsys):
    path = tmp_path / "image.yaml"
    path.write_bytes(b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR\xff\xfe")
    err = one_line_error(capsys, ["run", str(path)])
    assert err.startswith(f"granular: {path}: not a text (UTF-8) file")

