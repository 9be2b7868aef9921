"""The annotated MCAP read with Foxglove's own libraries (@mcap/core, @foxglove/rosmsg,
@foxglove/rosmsg2-serialization, @foxglove/rosmsg-serialization; pinned in tests/js/package.json
and package-lock.json, installed by this suite with `npm ci` on first use): /tf and /tf_static
decode, composing them links every URDF link to the sensor frame, and every marker's frame is in
that tree. Node.js and npm are required: without them these tests fail (they do not skip)."""

from __future__ import annotations

import json
import shutil
import subprocess
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from collision_sensing.app.options import Options
from collision_sensing.app.process import analyse, write_outputs
from collision_sensing.robots import builtin_urdf

from .pin_reference import load_quiet
from .tfread import Tree, read_tree

REPO = Path(__file__).resolve().parents[1]
JS = REPO / "tests" / "js"
SAMPLES = REPO / "sample_logs"


@pytest.fixture(scope="session")
def node_reader() -> list[str]:
    """The command that runs tests/js/read_annotated.mjs, its packages installed (npm ci)."""
    node, npm = shutil.which("node"), shutil.which("npm")
    if node is None or npm is None:
        pytest.fail(
            "Node.js and npm are needed to read the annotated MCAP with Foxglove's libraries "
            "(tests/test_foxglove_js.py); install Node.js 20 (it brings npm) and rerun pytest."
        )
    lock = JS / "package-lock.json"
    stamp = JS / "node_modules" / ".package-lock.json"
    if not stamp.exists() or stamp.stat().st_mtime < lock.stat().st_mtime:
        r = subprocess.run([npm, "ci", "--no-audit", "--no-fund"], cwd=JS, capture_output=True,
                           text=True, timeout=900)  # fmt: skip
        if r.returncode != 0:
            pytest.fail(f"`npm ci` in {JS} failed (exit {r.returncode}):\n{r.stderr[-3000:]}")
    return [node, str(JS / "read_annotated.mjs")]


def _read_js(cmd: list[str], path: Path) -> dict[str, Any]:
    r = subprocess.run([*cmd, str(path)], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    out: dict[str, Any] = json.loads(r.stdout)
    return out


def _tree_from_js(d: dict[str, Any]) -> Tree:
    def T(item: dict[str, Any]) -> np.ndarray:
        out = np.eye(4)
        out[:3, :3] = Rotation.from_quat(item["q"]).as_matrix()
        out[:3, 3] = item["t"]
        return out

    tree = Tree()
    for s in d["static"]:
        assert s["child"] not in tree.static
        tree.static[s["child"]] = (s["parent"], T(s))
    acc: dict[str, tuple[str, list[int], list[np.ndarray]]] = {}
    for m in d["tf"]:
        p, ts, Ts = acc.setdefault(m["child"], (m["parent"], [], []))
        assert p == m["parent"]
        ts.append(int(m["sec"]) * 10**9 + int(m["nsec"]))
        Ts.append(T(m))
    for child, (p, ts, Ts) in acc.items():
        order = np.argsort(ts, kind="stable")
        tree.moving[child] = (p, np.asarray(ts, np.int64)[order], np.asarray(Ts)[order])
    return tree


def _annotate(name: str, tmp: Path) -> Path:
    out = tmp / f"{name.split('.')[0]}.annotated.mcap"
    opts = Options(config=str(SAMPLES / f"{name.split('.')[0]}.toml"))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        _rec, res = analyse(SAMPLES / name, opts)
        write_outputs(SAMPLES / name, res, out=out, opts=opts)
    return out


@pytest.mark.parametrize("name", ["paper_static.mcap", "paper_async.bag", "paper_moving_ros2"])
def test_foxglove_libraries_read_the_tree_and_markers(
    name: str, node_reader: list[str], tmp_path: Path
) -> None:
    out = _annotate(name, tmp_path)
    d = _read_js(node_reader, out)
    assert d["problems"] == []
    chans = {c["topic"]: c for c in d["channels"]}
    ros1 = name.endswith(".bag")
    assert chans["/tf"]["schema"] == ("tf2_msgs/TFMessage" if ros1 else "tf2_msgs/msg/TFMessage")
    assert chans["/tf"]["encoding"] == ("ros1" if ros1 else "cdr")
    if ros1:
        assert chans["/tf_static"]["metadata"]["latching"] == "1"
    else:
        assert "durability: 1" in chans["/tf_static"]["metadata"]["offered_qos_profiles"]
    assert d["static"] and d["tf"] and d["markers"]
    tree = _tree_from_js(d)
    links = set(load_quiet(builtin_urdf("paper-arm")).links)
    assert links <= tree.frames
    sensor = "ft_sensor"
    for t in tree.moving["link1"][1][:: max(1, len(tree.moving["link1"][1]) // 20)]:
        for link in links:
            tree.between(sensor, link, int(t))  # one tree: every link reaches the sensor frame
    assert {m["frame_id"] for m in d["markers"]} <= tree.frames
    assert {m["frame_id"] for m in d["markers"]} == {e["link"] for e in d["events"]}
    assert all(m["frame_locked"] for m in d["markers"])
    labels = [m["text"] for m in d["markers"] if m["ns"] == "collision/label" and m["action"] == 0]
    assert len(labels) == len(d["events"]) and all(" N " in s and "mm" in s for s in labels)
    # Foxglove's decoders and ours (rosbags) read the same numbers.
    ref = read_tree(out)
    assert set(ref.moving) == set(tree.moving) and set(ref.static) == set(tree.static)
    for child, (p, ts, Ts) in ref.moving.items():
        assert tree.moving[child][0] == p
        np.testing.assert_array_equal(tree.moving[child][1], ts)
        np.testing.assert_allclose(tree.moving[child][2], Ts, atol=1e-15, rtol=0)
