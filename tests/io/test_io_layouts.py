"""Property test: for any JointState / WrenchStamped shape, the bulk decoder returns what
rosbags' own deserialiser reads from the same bytes (both encodings)."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from collision_sensing.io import rosmsg as R
from collision_sensing.io.decode import JointDecoder, WrenchDecoder

names = st.lists(st.text("abcxyz_0123456789", min_size=1, max_size=12), max_size=8, unique=True)
frames = st.text("abcdefghij_/", max_size=20)


def _batch(payloads: list[bytes]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    lens = np.array([len(p) for p in payloads], np.int64)
    starts = np.concatenate([[0], np.cumsum(lens)[:-1]]).astype(np.int64)
    return np.frombuffer(b"".join(payloads), np.uint8), starts, lens


@settings(max_examples=60, deadline=None)
@given(
    encoding=st.sampled_from(["cdr", "ros1"]),
    frame=frames,
    joint_names=names,
    has_vel=st.booleans(),
    has_eff=st.booleans(),
    n=st.integers(1, 20),
    seed=st.integers(0, 2**16),
)
def test_joint_state_bulk_equals_rosbags(encoding, frame, joint_names, has_vel, has_eff, n, seed):
    rng = np.random.default_rng(seed)
    store = R.typestore(encoding)
    JS, H, T = (
        store.types[k]
        for k in (R.JOINT_STATE, "std_msgs/msg/Header", "builtin_interfaces/msg/Time")
    )
    ser = store.serialize_ros1 if encoding == "ros1" else store.serialize_cdr
    j = len(joint_names)
    payloads, truth = [], []
    for i in range(n):
        q = rng.normal(size=j)
        v = rng.normal(size=j) if has_vel else np.zeros(0)
        e = rng.normal(size=j) if has_eff else np.zeros(0)
        hdr = {"seq": i} if encoding == "ros1" else {}
        t = int(rng.integers(0, 2**31)) * 1_000_000_000 + int(rng.integers(0, 10**9))
        msg = JS(
            header=H(**hdr, stamp=T(sec=t // 10**9, nanosec=t % 10**9), frame_id=frame),
            name=list(joint_names),
            position=q,
            velocity=v,
            effort=e,
        )
        payloads.append(bytes(ser(msg, R.JOINT_STATE)))
        truth.append((t, q, v, e))
    dec = JointDecoder("/j", encoding)
    dec.add(*_batch(payloads))
    order = np.argsort([x[0] for x in truth], kind="stable")
    t_ns, got_names, fields = dec.result()
    assert got_names == tuple(joint_names)
    np.testing.assert_array_equal(t_ns, np.array([truth[k][0] for k in order]))
    if j:
        np.testing.assert_array_equal(fields["position"], np.array([truth[k][1] for k in order]))
        if has_vel:
            np.testing.assert_array_equal(
                fields["velocity"], np.array([truth[k][2] for k in order])
            )
        else:
            assert fields["velocity"] is None
    assert dec.n_generic == 0


@settings(max_examples=40, deadline=None)
@given(
    encoding=st.sampled_from(["cdr", "ros1"]),
    frame_list=st.lists(frames, min_size=1, max_size=6),
    seed=st.integers(0, 2**16),
)
def test_wrench_bulk_with_changing_frames(encoding, frame_list, seed):
    rng = np.random.default_rng(seed)
    n = 30
    t = np.cumsum(rng.integers(1, 10**7, n)).astype(np.int64)
    w = rng.normal(size=(n, 6))
    which = rng.integers(0, len(frame_list), n)
    payloads = [
        R.serialize_wrench(t[i : i + 1], w[i : i + 1], frame_list[which[i]], encoding)[0].tobytes()
        for i in range(n)
    ]
    dec = WrenchDecoder("/ft", encoding)
    dec.add(*_batch(payloads))
    got_t, got_w, counts = dec.result()
    np.testing.assert_array_equal(got_t, t)
    np.testing.assert_array_equal(got_w, w)
    assert sum(counts.values()) == n
    assert dec.n_generic == 0


@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 2**16),
    n_batches=st.integers(1, 5),
    encoding=st.sampled_from(["cdr", "ros1"]),
)
def test_joint_states_with_varying_shapes_across_batches(seed, n_batches, encoding):
    """Messages whose joint sets, orders and optional fields change, split over several batches:
    the union of names in first-seen order, NaN wherever a message lacks a value."""
    rng = np.random.default_rng(seed)
    pool = ["j1", "j2", "j3", "gripper", "wrist_extra"]
    msgs = []
    for i in range(int(rng.integers(1, 40))):
        k = int(rng.integers(1, len(pool) + 1))
        nm = [pool[x] for x in rng.permutation(len(pool))[:k]]
        q = rng.normal(size=k)
        v = rng.normal(size=k) if rng.random() < 0.5 else None
        e = rng.normal(size=k) if rng.random() < 0.3 else None
        msgs.append((i * 1000 + 5, nm, q, v, e))
    payloads = [
        R.serialize_joint_state(
            np.array([t]),
            nm,
            q[None],
            None if v is None else v[None],
            None if e is None else e[None],
            encoding,
        )[0].tobytes()
        for t, nm, q, v, e in msgs
    ]
    names: list[str] = []
    for _, nm, *_ in msgs:
        names += [x for x in nm if x not in names]
    col = {x: i for i, x in enumerate(names)}
    want = {
        key: np.full((len(msgs), len(names)), np.nan) for key in ("position", "velocity", "effort")
    }
    for i, (_, nm, q, v, e) in enumerate(msgs):
        for key, vals in (("position", q), ("velocity", v), ("effort", e)):
            if vals is not None:
                want[key][i, [col[x] for x in nm]] = vals
    dec = JointDecoder("/j", encoding)
    cuts = sorted(rng.integers(0, len(payloads) + 1, n_batches - 1).tolist())
    for a, b in zip([0, *cuts], [*cuts, len(payloads)], strict=True):
        if b > a:
            dec.add(*_batch(payloads[a:b]))
    _t, got_names, fields = dec.result()
    assert got_names == tuple(names)
    for key in ("position", "velocity", "effort"):
        if np.isnan(want[key]).all() and fields[key] is None:
            continue
        np.testing.assert_array_equal(fields[key], want[key])
