"""The annotated MCAP's robot: /tf_static and /tf put every URDF link in one tree with the sensor
frame; each event's link-frame point, carried through the written /tf at t_peak, is the events
CSV's sensor-frame point; the /tf link poses are Pinocchio's forward kinematics; an input's own
/tf is kept as it is; the markers sit in the contact link's frame."""

from __future__ import annotations

import csv
import warnings
from pathlib import Path

import numpy as np
import pytest

from collision_sensing.app.options import Options
from collision_sensing.app.process import analyse, write_outputs
from collision_sensing.core.model import build_arm
from collision_sensing.core.tftree import robot_tf, tf_samples
from collision_sensing.io import write_annotated, write_log
from collision_sensing.io.tfmsg import TF_STATIC_QOS
from collision_sensing.robots import builtin_urdf
from collision_sensing.sim.scenarios import SCENARIOS
from collision_sensing.sim.simulate import simulate, write_simulation

from .fixtures import PANDA, UR5, erd_urdf
from .pin_reference import load_quiet
from .tfread import Tree, read_tree

REPO = Path(__file__).resolve().parents[1]
SAMPLES = REPO / "sample_logs"
SAMPLE_LOGS = [
    "paper_static.mcap",
    "paper_moving.mcap",
    "paper_ambiguous.mcap",
    "paper_sliding.mcap",
    "paper_async.bag",
    "paper_moving_ros2",
]


def _localize(log: Path, config: Path, tmp: Path) -> tuple[Path, list[dict[str, str]]]:
    out, ev_csv = tmp / "out.mcap", tmp / "events.csv"
    opts = Options(config=str(config))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        _rec, res = analyse(log, opts)
        write_outputs(log, res, out=out, events_csv=ev_csv, opts=opts)
    with open(ev_csv, newline="") as f:
        return out, list(csv.DictReader(f))


def _check_geometry(out: Path, rows: list[dict[str, str]], urdf_links: set[str]) -> Tree:
    tree = read_tree(out)
    # Every URDF link is in the tree, linked to the sensor frame.
    assert urdf_links <= tree.frames
    sensor = rows[0]["frame"] if rows else "ft_sensor"
    t_any = int(next(iter(tree.moving.values()))[1][0])
    for link in urdf_links:
        tree.between(sensor, link, t_any)
    # Each event's link point through the written /tf at t_peak is its sensor-frame point.
    for row in rows:
        t_peak = round(float(row["t_peak"]) * 1e9)
        # the CSV's seconds are rounded; the stamp is the /tf stamp nearest to them
        stamps = tree.moving[next(iter(tree.moving))][1]
        t_peak = int(stamps[np.argmin(np.abs(stamps - t_peak))])
        T = tree.between(row["frame"], row["link"], t_peak)
        lp = np.array([float(row[f"link_point_{a}"]) for a in "xyz"])
        p = np.array([float(row[f"point_{a}"]) for a in "xyz"])
        np.testing.assert_allclose(T[:3, :3] @ lp + T[:3, 3], p, atol=1e-6, rtol=0)
    # The markers: in the contact link's frame, frame_locked, one ADD and one DELETE per event.
    adds = [m for _t, m in tree.markers if m.action == 0]
    dels = [m for _t, m in tree.markers if m.action == 2]
    assert len(adds) == len(dels) == 3 * len(rows)
    by_event = {int(r["event"]): r for r in rows}
    for m in adds:
        assert m.frame_locked and m.header.frame_id == by_event[m.id]["link"]
        assert m.header.frame_id in tree.frames
    return tree


def _urdf_links(urdf: str) -> set[str]:
    return set(load_quiet(urdf).links)


@pytest.mark.parametrize("name", SAMPLE_LOGS)
def test_sample_log_events_through_the_written_tf(name: str, tmp_path: Path) -> None:
    log = SAMPLES / name
    stem = name.split(".")[0]
    out, rows = _localize(log, SAMPLES / f"{stem}.toml", tmp_path)
    assert rows
    tree = _check_geometry(out, rows, _urdf_links(builtin_urdf("paper-arm")))
    assert tree.channels["/tf_static"] == 1


@pytest.mark.parametrize("scenario", sorted(SCENARIOS))
def test_scenario_events_through_the_written_tf(scenario: str, tmp_path: Path) -> None:
    sim = simulate(scenario, urdf=builtin_urdf("paper-arm"), sensor_link="ft_sensor", seed=23,
                   duration_s=4.0 if scenario != "no-collision" else 3.0)  # fmt: skip
    log, _truth, toml = write_simulation(sim, tmp_path / f"{scenario}.mcap")
    out, rows = _localize(log, toml, tmp_path)
    assert bool(rows) == (scenario != "no-collision")
    _check_geometry(out, rows, _urdf_links(builtin_urdf("paper-arm")))


def test_tf_rate_is_the_joint_rate_capped_and_events_are_exact(tmp_path: Path) -> None:
    """The paper logs have joints at 500 Hz: /tf at 100 Hz (default) or at the setting, plus a
    message at each event's onset, peak and end."""
    log = SAMPLES / "paper_static.mcap"
    out, rows = _localize(log, SAMPLES / "paper_static.toml", tmp_path)
    stamps = read_tree(out).moving["link1"][1]
    extra = {round(float(r[k]) * 1e9) for r in rows for k in ("t_onset", "t_peak", "t_end")}
    regular = np.array([t for t in stamps if min(abs(t - e) for e in extra) > 1000])
    dt = np.diff(regular) * 1e-9
    assert np.median(dt) == pytest.approx(0.01, abs=2e-6)
    assert dt.min() >= 0.01 - 2e-6
    assert len(stamps) - len(regular) == 3 * len(rows)
    cfg = tmp_path / "rate.toml"
    cfg.write_text((SAMPLES / "paper_static.toml").read_text() + "\n[annotate]\ntf_rate_hz = 25\n")
    out2, _ = _localize(log, cfg, tmp_path)
    s2 = read_tree(out2).moving["link1"][1]
    assert np.median(np.diff(s2)) * 1e-9 == pytest.approx(0.04, abs=2e-6)


def test_tf_samples_slots() -> None:
    t = np.arange(0, 10**9, 10**6, dtype=np.int64)  # 1 kHz
    ok = np.ones(t.size, bool)
    ok[:50] = False
    idx = tf_samples(t, ok, 100.0, np.array([123_000_000, 7_777_777]))  # second: no sample
    assert idx[0] == 50 and 123 in idx and np.all(np.diff(idx) > 0)
    assert np.setdiff1d(np.diff(t[idx[idx != 123]]), [10**7]).size == 0


# --------------------------------------------------------------------------- Pinocchio


def _strip_geometry(urdf: str) -> str:
    import xml.etree.ElementTree as ET

    root = ET.fromstring(urdf)
    for link in root.findall("link"):
        for tag in ("visual", "collision"):
            for el in link.findall(tag):
                link.remove(el)
    return ET.tostring(root, encoding="unicode")


def _erd(name: str) -> str:
    return _strip_geometry(erd_urdf({"panda": PANDA, "ur5": UR5}[name]).read_text())


@pytest.mark.parametrize("robot", ["panda", "ur5"])
def test_tf_link_poses_are_pinocchio_forward_kinematics(robot: str, tmp_path: Path) -> None:
    import pinocchio as pin

    urdf = _erd(robot)
    model = load_quiet(urdf)
    arm = build_arm(model, model.root)
    rng = np.random.default_rng(4)
    n = 200
    t = 10**9 + np.arange(n, dtype=np.int64) * 10**7
    lo = np.where(np.isfinite(arm.joint_lower), arm.joint_lower, -np.pi)
    hi = np.where(np.isfinite(arm.joint_upper), arm.joint_upper, np.pi)
    q = rng.uniform(lo, hi, size=(n, arm.n_joints))
    # A mimic joint's state follows its leader (URDF <mimic>, as the robot itself does).
    for k in np.flatnonzero(arm.mimic_leader >= 0):
        q[:, k] = arm.mimic_multiplier[k] * q[:, arm.mimic_leader[k]] + arm.mimic_offset[k]
    src = write_log(tmp_path / "in.mcap", "mcap", ft_t_ns=t, wrench=np.zeros((n, 6)),
                    ft_frame=model.root, joint_t_ns=t, joint_names=arm.joint_names,
                    joint_position=q, urdf=urdf)  # fmt: skip
    out = write_annotated(src, tmp_path / "out.mcap", ext_t_ns=t, ext_wrench=np.zeros((n, 6)),
                          frame=model.root, events=[], tf=robot_tf(arm, t, q))  # fmt: skip
    tree = read_tree(out)
    assert set(model.links) <= tree.frames
    pm = pin.buildModelFromXML(urdf)
    pd = pm.createData()
    worst = 0.0
    for k in rng.choice(n, 40, replace=False):
        qp = pin.neutral(pm)
        for j, name in enumerate(arm.joint_names):
            jid = pm.getJointId(name)
            iq = pm.idx_qs[jid]
            if pm.nqs[jid] == 2:
                qp[iq], qp[iq + 1] = np.cos(q[k, j]), np.sin(q[k, j])
            else:
                qp[iq] = q[k, j]
        pin.framesForwardKinematics(pm, pd, qp)
        for link in model.links:
            fid = pm.getFrameId(link, pin.BODY)
            assert fid < len(pm.frames), link
            root, T = tree.to_root(link, int(t[k]))
            assert root == model.root
            ref = pd.oMf[fid]
            worst = max(worst, float(np.abs(T[:3, 3] - ref.translation).max()))
            np.testing.assert_allclose(T[:3, 3], ref.translation, atol=1e-9, rtol=0)
            np.testing.assert_allclose(T[:3, :3], ref.rotation, atol=1e-9, rtol=0)
    print(f"{robot}: worst |Δp| {worst:.2e} m over {len(model.links)} links")


# --------------------------------------------------------------------------- the input's own /tf


def _tf_input(tmp: Path, frames: list[tuple[str, str]]) -> tuple[Path, np.ndarray, object]:
    """A paper-arm log with its own /tf (and /tf_static) carrying these (parent, child) frames."""
    from mcap.reader import make_reader
    from mcap.writer import Writer

    from collision_sensing.io.msgdefs import msgdef
    from collision_sensing.io.tfmsg import serialize_tf

    urdf = builtin_urdf("paper-arm")
    arm = build_arm(load_quiet(urdf), "ft_sensor")
    n = 300
    t = 10**9 + np.arange(n, dtype=np.int64) * 2 * 10**6
    q = np.sin(np.arange(n)[:, None] * 0.01 + np.arange(arm.n_joints))
    base = write_log(tmp / "base.mcap", "mcap", ft_t_ns=t, wrench=np.zeros((n, 6)),
                     ft_frame="ft_sensor", joint_t_ns=t, joint_names=arm.joint_names,
                     joint_position=q, urdf=urdf)  # fmt: skip
    src = tmp / "in.mcap"
    edges = tuple(frames)
    tr = np.zeros((n, len(edges), 3))
    rot = np.zeros((n, len(edges), 4))
    rot[..., 3] = 1.0
    tf_bytes = serialize_tf(t, edges, tr, rot, "cdr")
    with open(base, "rb") as f, open(src, "wb") as g:
        r = make_reader(f)
        summ = r.get_summary()
        w = Writer(g)
        w.start(profile="ros2", library="test")
        ids = {}
        for s in summ.schemas.values():
            ids[s.id] = w.register_schema(s.name, s.encoding, s.data)
        cmap = {c.id: w.register_channel(c.topic, c.message_encoding, ids[c.schema_id], c.metadata)
                for c in summ.channels.values()}  # fmt: skip
        sid = w.register_schema("tf2_msgs/msg/TFMessage", "ros2msg",
                                msgdef("tf2_msgs/msg/TFMessage", "cdr")[0].encode())  # fmt: skip
        ctf = w.register_channel("/tf", "cdr", sid, {})
        for k in range(n):
            w.add_message(ctf, int(t[k]), tf_bytes[k].tobytes(), int(t[k]), k)
        for _s, c, m in r.iter_messages():
            w.add_message(cmap[c.id], m.log_time, m.data, m.publish_time, m.sequence)
        w.finish()
    return src, t, arm


def _messages(path: Path) -> dict[str, list[tuple[int, int, bytes]]]:
    from mcap.reader import make_reader

    out: dict[str, list[tuple[int, int, bytes]]] = {}
    with open(path, "rb") as f:
        for _s, c, m in make_reader(f).iter_messages(log_time_order=False):
            out.setdefault(c.topic, []).append((m.log_time, m.sequence, bytes(m.data)))
    return out


def test_input_with_the_robots_tf_is_kept_and_nothing_added(tmp_path: Path) -> None:
    urdf_model = load_quiet(builtin_urdf("paper-arm"))
    edges = [(j.parent, j.child) for j in urdf_model.joints]
    src, t, arm = _tf_input(tmp_path, edges)
    tf = robot_tf(arm, t, np.zeros((t.size, arm.n_joints)))
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # and no note
        out = write_annotated(src, tmp_path / "out.mcap", ext_t_ns=t,
                              ext_wrench=np.zeros((t.size, 6)), frame="ft_sensor", events=[],
                              tf=tf)  # fmt: skip
    before, after = _messages(src), _messages(out)
    for topic, msgs in before.items():
        assert after[topic] == msgs, topic
    assert "/tf_static" not in after
    tree = read_tree(out)
    assert tree.channels["/tf"] == t.size  # one /tf channel: the input's


def test_input_tf_lacking_the_robot_gets_only_the_missing_frames(tmp_path: Path) -> None:
    src, t, arm = _tf_input(tmp_path, [("map", "world"), ("world", "ft_sensor"), ("map", "cam")])
    tf = robot_tf(arm, t, np.zeros((t.size, arm.n_joints)))
    with pytest.warns(UserWarning, match="has its own /tf without the robot's frame"):
        out = write_annotated(src, tmp_path / "out.mcap", ext_t_ns=t,
                              ext_wrench=np.zeros((t.size, 6)), frame="ft_sensor", events=[],
                              tf=tf)  # fmt: skip
    before, after = _messages(src), _messages(out)
    for topic, msgs in before.items():
        assert after[topic][: len(msgs)] == msgs, topic
    tree = read_tree(out)
    ours = {c for _p, c, _t, _r in tf.static} | set(tf.child)
    assert tree.parent("ft_sensor") == "world" and "link0" in tree.static
    assert set(tree.moving) == {"world", "ft_sensor", "cam"} | set(tf.child)
    assert "ft_sensor" not in tree.static  # not duplicated
    for link in ours:
        tree.between("ft_sensor", link, int(tf.t_ns[0]))


def test_annotated_input_replaces_its_collision_channels(tmp_path: Path) -> None:
    # issue 19: a run on an annotated MCAP leaves out its /collision/* channels (with a note)
    # instead of writing them twice; everything else of the input is copied as it is
    from mcap.reader import make_reader

    log = SAMPLES / "paper_static.mcap"
    out, rows = _localize(log, SAMPLES / "paper_static.toml", tmp_path)
    (tmp_path / "again").mkdir()
    opts = Options(config=str(SAMPLES / "paper_static.toml"))
    _rec, res = analyse(out, opts)
    again = tmp_path / "again" / "out.mcap"
    with pytest.warns(UserWarning, match="already an annotated MCAP: its /collision/events, "
                      "/collision/external_wrench, /collision/markers channel"):  # fmt: skip
        write_outputs(out, res, out=again, opts=opts)
    with open(again, "rb") as f:
        summ = make_reader(f).get_summary()
    assert summ is not None
    topics = [c.topic for c in summ.channels.values()]
    assert len(topics) == len(set(topics))  # every channel once
    first, second = _messages(out), _messages(again)
    assert set(first) == set(second)
    for topic, msgs in first.items():
        if topic.startswith("/collision/"):  # this run's: the same analysis, the same count
            assert len(second[topic]) == len(msgs), topic
        else:
            assert second[topic] == msgs, topic
    assert len(rows) == len(res.events) == 4
    with open(again, "rb") as f:
        names = [m.name for m in make_reader(f).iter_metadata()]
    assert names.count("collision_sensing/stream_offsets") == 1


def test_tf_static_is_latched_for_ros2_and_ros1(tmp_path: Path) -> None:
    from mcap.reader import make_reader

    for name, key, value in (
        ("paper_static.mcap", "offered_qos_profiles", TF_STATIC_QOS),
        ("paper_async.bag", "latching", "1"),
    ):
        d = tmp_path / name
        d.mkdir()
        out, _ = _localize(SAMPLES / name, SAMPLES / f"{name.split('.')[0]}.toml", d)
        with open(out, "rb") as f:
            r = make_reader(f)
            summ = r.get_summary()
            ch = next(c for c in summ.channels.values() if c.topic == "/tf_static")
            assert ch.metadata[key] == value
            static = next(r.iter_messages(topics=["/tf_static"]))[2]
            assert static.log_time == summ.statistics.message_start_time  # none before it


def test_cs_info_recognises_an_annotated_mcap(tmp_path: Path) -> None:
    from .cli_run import cs

    log = SAMPLES / "paper_static.mcap"
    out, rows = _localize(log, SAMPLES / "paper_static.toml", tmp_path)
    code, text, err = cs("info", str(out))
    assert code == 0, err
    lines = text.splitlines()
    for topic in ("/collision/external_wrench", "/collision/events", "/collision/markers",
                  "/tf_static", "/tf"):  # fmt: skip
        row = next(s for s in lines if s.startswith(topic + " "))
        assert "written by cs" in row
    assert f"{len(rows)} collisions" in text
    for r in rows:  # every event's row: number, link, |F|
        assert any(
            s.split("│")[1].strip() == r["event"]
            and r["link"] in s
            and f"{float(r['force_norm']):.1f}" in s
            for s in lines
            if s.count("│") > 3
        ), r
    code, text, _ = cs("info", str(log))  # the input: nothing of the kind
    assert code == 0 and "written by cs" not in text and "annotated by cs" not in text


def test_compiled_and_numpy_relative_transforms_agree() -> None:
    from scipy.spatial.transform import Rotation

    from collision_sensing.core import _tf_kernel, tftree

    if _tf_kernel.relative_kernel is None:
        pytest.skip("numba is not installed: only the numpy path exists")
    R = Rotation.random(4000, random_state=2).as_matrix().reshape(1000, 4, 3, 3)
    p = np.random.default_rng(1).normal(size=(1000, 4, 3))
    par, chi = np.array([0, 1, 2, 0]), np.array([1, 2, 3, 3])
    tr, qu = np.empty((1000, 4, 3)), np.empty((1000, 4, 4))
    _tf_kernel.relative_kernel(R, p, par, chi, tr, qu)
    tn, qn = tftree._relative_numpy(R, p, par, chi)
    np.testing.assert_allclose(tr, tn, atol=1e-14)
    np.testing.assert_allclose(qu, qn, atol=1e-14)
    # and against scipy: the child's pose in the parent's frame
    ref = Rotation.from_matrix(np.einsum("nji,njk->nik", R[:, par[1]], R[:, chi[1]]))
    q = ref.as_quat()
    q *= np.sign(q[:, 3:4])
    np.testing.assert_allclose(qu[:, 1], q, atol=1e-12)


def test_foxglove_layout_refers_to_what_the_annotated_mcap_has(tmp_path: Path) -> None:
    import json

    lay = json.loads((REPO / "docs" / "foxglove-layout.json").read_text())

    def leaves(node: object) -> list[str]:
        if isinstance(node, str):
            return [node]
        assert isinstance(node, dict) and node["direction"] in ("row", "column")
        return leaves(node["first"]) + leaves(node["second"])

    panels = leaves(lay["layout"])
    assert sorted(panels) == sorted(lay["configById"])
    assert {p.split("!")[0] for p in panels} == {"3D", "Plot", "RawMessages"}
    out, rows = _localize(SAMPLES / "paper_static.mcap", SAMPLES / "paper_static.toml", tmp_path)
    tree = read_tree(out)
    three_d = next(v for k, v in lay["configById"].items() if k.startswith("3D!"))
    assert three_d["followTf"] == load_quiet(builtin_urdf("paper-arm")).root
    assert three_d["followTf"] in tree.frames
    topics = set(tree.channels)
    assert set(three_d["topics"]) <= topics
    raw = next(v for k, v in lay["configById"].items() if k.startswith("RawMessages!"))
    assert raw["topicPath"] == "/collision/events"
    script = next(iter(lay["userNodes"].values()))["sourceCode"]
    assert '"/collision/external_wrench"' in script and "/studio_script/cs_wrench_norms" in script
    plot = next(v for k, v in lay["configById"].items() if k.startswith("Plot!"))
    for p in plot["paths"]:
        topic = p["value"].split(".")[0]
        assert topic in topics or topic == "/studio_script/cs_wrench_norms", topic
