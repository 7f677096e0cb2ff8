"""Reading tightpack recordings from Python: every channel, with the protobuf
decoder built from the schemas stored in the file, checked against the values
the writer logged (the sidecar ``expected.json`` of ``record_demo``); crashed
and truncated files; behaviour-cloning batches.

The recordings are written by the Rust example ``env/examples/record_demo.rs``
(run through cargo) so these tests do not need the compiled bindings.
"""

from __future__ import annotations

import importlib.util
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("mcap")
pytest.importorskip("mcap_protobuf")

from google.protobuf import descriptor_pb2  # noqa: E402
from mcap.reader import make_reader  # noqa: E402
from mcap_protobuf.decoder import DecoderFactory  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]

try:  # the installed package (maturin build)
    from tightpack import datasets  # noqa: E402
except ImportError:  # the source tree, before the bindings are built
    _spec = importlib.util.spec_from_file_location(
        "tightpack_datasets", ROOT / "python" / "tightpack" / "datasets.py"
    )
    datasets = importlib.util.module_from_spec(_spec)
    sys.modules["tightpack_datasets"] = datasets  # dataclasses look the module up
    _spec.loader.exec_module(datasets)


def _demo(out: Path, *extra: str) -> tuple[Path, dict]:
    if shutil.which("cargo") is None:
        pytest.skip("cargo not available to write the demo recording")
    cmd = ["cargo", "run", "-q", "--offline", "-p", "tightpack-env", "--example", "record_demo", "--", str(out), *extra]
    r = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
    if "--crash" not in extra:
        assert r.returncode == 0, r.stderr
    else:
        assert r.returncode != 0, "the crash run must die"
    return out / "demo.mcap", json.loads((out / "expected.json").read_text())


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    return _demo(tmp_path_factory.mktemp("demo"))


@pytest.fixture(scope="module")
def demo_u16(tmp_path_factory):
    return _demo(tmp_path_factory.mktemp("demo_u16"), "--u16", "--steps", "5")


@pytest.fixture(scope="module")
def demo_crash(tmp_path_factory):
    return _demo(tmp_path_factory.mktemp("demo_crash"), "--crash", "--steps", "7")


def _pose(tr, rot):
    return [tr.x, tr.y, tr.z, rot.x, rot.y, rot.z, rot.w]


EXPECTED_TOPICS = {
    "/camera/init/depth",
    "/camera/init/mask",
    "/camera/init/calibration",
    "/camera/init/points",
    "/camera/goal/depth",
    "/camera/goal/mask",
    "/camera/goal/calibration",
    "/tf",
    "/scene",
    "/action",
    "/reward",
    "/primitive",
    "/metrics",
}


def test_plain_mcap_reader_decodes_every_channel(demo):
    """The stock ``mcap`` reader + ``mcap-protobuf-support`` read the file (index and all)."""
    path, exp = demo
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory(), datasets.JsonDecoderFactory()])
        summary = reader.get_summary()
        assert summary is not None and summary.statistics.message_count == exp["messages"]
        assert len(summary.chunk_indexes) > 0
        counts: dict[str, int] = {}
        for schema, channel, message, decoded in reader.iter_decoded_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            if channel.message_encoding == "protobuf":
                assert schema.name.startswith("foxglove.")
                assert type(decoded).DESCRIPTOR.full_name == schema.name
            else:
                assert channel.message_encoding == "json" and isinstance(decoded, dict)
        assert set(counts) == EXPECTED_TOPICS
        n = len(exp["steps"])
        assert counts["/camera/goal/depth"] == n and counts["/tf"] == 3 * n
        assert counts["/metrics"] == 1
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        assert meta["tightpack"]["seed"] == str(exp["seed"])
        names = {a.name for a in reader.iter_attachments()}
        assert names == {"cell.toml", "scenario.toml"}


def test_schemas_are_descriptor_sets_and_json_schemas(demo):
    path, _ = demo
    rec = datasets.read_recording(path)
    for name, schema in rec.schemas.items():
        if schema.encoding == "protobuf":
            fds = descriptor_pb2.FileDescriptorSet.FromString(schema.data)
            short = name.split(".")[-1]
            assert any(m.name == short for f in fds.file for m in f.message_type), name
        else:
            assert schema.encoding == "jsonschema"
            assert json.loads(schema.data)["title"] == name


def test_values_match_what_was_logged(demo):
    path, exp = demo
    rec = datasets.read_recording(path)
    assert rec.finished and not rec.truncated
    assert len(rec.messages) == exp["messages"]
    assert set(rec.topics()) == EXPECTED_TOPICS

    meta = rec.meta
    assert meta["seed"] == "42" and meta["scenario"] == "demo" and meta["policy"] == "V1"
    assert meta["time_base"] == "simulation_ns" and meta["depth_encoding"] == "32FC1"
    assert "[tool]" in rec.attachment_text("cell.toml")
    assert rec.attachment_text("scenario.toml") == 'object = "soap"\ncount = 3\n'

    steps = exp["steps"]
    w, h = exp["width"], exp["height"]
    k = exp["intrinsics"]
    for ci, cam in enumerate(exp["cameras"]):
        depth = rec.topic(f"/camera/{cam}/depth")
        masks = rec.topic(f"/camera/{cam}/mask")
        cals = rec.topic(f"/camera/{cam}/calibration")
        assert len(depth) == len(masks) == len(cals) == len(steps)
        for s, d, m, c in zip(steps, depth, masks, cals):
            assert d.log_time_ns == m.log_time_ns == s["t_obs_ns"], "log time = simulation time"
            ts = d.value.timestamp
            assert ts.seconds * 10**9 + ts.nanos == s["t_obs_ns"]
            img = datasets.depth_image(d.value)
            assert img.shape == (h, w) and img.dtype == np.float32
            assert img.astype(np.float64).sum() == pytest.approx(s["depth_sum"][cam], rel=1e-12)
            assert img[0, 0] == 0.0, "no-return pixel"
            mk = datasets.mask_image(m.value)
            assert mk.shape == (h, w) and mk.dtype == np.uint16
            box = mk[8:16, :][(mk[8:16, :] > 0) & (mk[8:16, :] < 100)]
            assert set(np.unique(box)) == {1 + s["step"] % 3}
            assert list(c.value.K) == [k["fx"], 0, k["cx"], 0, k["fy"], k["cy"], 0, 0, 1]
            assert c.value.frame_id == f"camera_{cam}"
        # The camera transform arrives with each frame on /tf.
        cam_tfs = [
            t for msg in rec.topic("/tf") for t in msg.value.transforms if t.child_frame_id == f"camera_{cam}"
        ]
        assert len(cam_tfs) == len(steps)
        assert _pose(cam_tfs[0].translation, cam_tfs[0].rotation) == exp["camera_poses"][ci]

    body_tfs = [m for m in rec.topic("/tf") if m.value.transforms[0].child_frame_id == "tool"]
    assert len(body_tfs) == len(steps)
    scenes = rec.topic("/scene")
    clouds = rec.topic("/camera/init/points")
    for s, tf, sc, pc in zip(steps, body_tfs, scenes, clouds):
        by_name = {t.child_frame_id: t for t in tf.value.transforms}
        assert _pose(by_name["tool"].translation, by_name["tool"].rotation) == s["tool"]
        for i, p in enumerate(s["objects"]):
            t = by_name[f"object_{i}"]
            assert t.parent_frame_id == "world"
            assert _pose(t.translation, t.rotation) == p
        ents = {e.id: e for e in sc.value.entities}
        assert set(ents) == {"object_0", "object_1", "object_2", "bin_wall_0", "tool"}
        for i, p in enumerate(s["objects"]):
            cube = ents[f"object_{i}"].cubes[0]
            assert _pose(cube.pose.position, cube.pose.orientation) == p
            assert [cube.size.x, cube.size.y, cube.size.z] == pytest.approx([0.095, 0.068, 0.033], abs=1e-15)
        pts, ids = datasets.point_cloud(pc.value)
        assert pts.shape == (10, 3) and ids.tolist() == [i % 4 for i in range(10)]
        np.testing.assert_array_equal(pts[:, 2], np.float32(s["cloud_z"]))

    actions = [m.value for m in rec.topic("/action")]
    rewards = rec.topic("/reward")
    assert [a["vector"] for a in actions] == [s["action"] for s in steps]
    for s, r in zip(steps, rewards):
        assert r.log_time_ns == s["t_rew_ns"]
        assert r.value["reward"] == s["reward"] and r.value["terms"] == s["terms"]
        assert r.value["terminated"] == s["done"]
    prims = rec.topic("/primitive")
    assert [p.value["kind"] for p in prims] == ["pick"] * len(steps)
    assert [p.value["success"] for p in prims] == [s["step"] % 2 == 0 for s in steps]
    assert rec.topic("/metrics")[0].value == exp["metrics"]


def test_u16_depth_is_in_depth_units(demo_u16, demo):
    path, exp = demo_u16
    rec = datasets.read_recording(path)
    unit = float(rec.meta["depth_unit_m"])
    assert rec.meta["depth_encoding"] == "16UC1" and unit == exp["depth_unit_m"]
    ref = datasets.read_recording(demo[0], topics=["/camera/goal/depth"]).topic("/camera/goal/depth")
    for m, r in zip(rec.topic("/camera/goal/depth"), ref):
        assert m.value.encoding == "16UC1"
        with pytest.raises(ValueError):
            datasets.depth_image(m.value)
        d = datasets.depth_image(m.value, unit)
        exact = datasets.depth_image(r.value)
        assert np.abs(d - exact).max() <= unit / 2 + 1e-7
        assert (d == 0).sum() == (exact == 0).sum()
    # The episode loader converts 16UC1 with the recorded unit.
    ep = datasets.load_episode(path)
    ref_ep = datasets.load_episode(demo[0])
    assert ep.depth["goal"].dtype == np.float32 and ep.action.shape == (5, 3)
    assert np.abs(ep.depth["goal"] - ref_ep.depth["goal"][:5]).max() <= unit / 2 + 1e-7


def test_crashed_recording_reads_to_the_last_message(demo_crash):
    path, exp = demo_crash
    rec = datasets.read_recording(path)
    assert not rec.finished
    assert len(rec.messages) == exp["messages"], "every completed message survives the abort"
    assert rec.meta["seed"] == "42"
    assert len(rec.topic("/action")) == len(exp["steps"]) == 7
    assert rec.topic("/metrics")[0].value == exp["metrics"]
    # The dataset loader works on the crashed file too.
    ep = datasets.load_episode(path)
    assert ep.action.shape == (7, 3) and ep.done[-1]


def test_every_truncation_reads_a_prefix(demo, tmp_path):
    path, exp = demo
    data = path.read_bytes()
    full = datasets.read_recording(path)
    prev = 0
    cut = tmp_path / "cut.mcap"
    for n in list(range(8, len(data), max(1, len(data) // 97))) + [len(data)]:
        cut.write_bytes(data[:n])
        r = datasets.read_recording(cut)
        got = [(m.topic, m.sequence, m.log_time_ns) for m in r.messages]
        ref = [(m.topic, m.sequence, m.log_time_ns) for m in full.messages[: len(got)]]
        assert got == ref, f"cut at {n}: not a prefix"
        assert len(got) >= prev
        assert r.finished == (n == len(data))
        prev = len(got)
    assert prev == exp["messages"]


def test_a_chunk_the_writer_never_closed_reads_as_truncated(demo, tmp_path):
    """SIGKILL inside a chunk leaves mcap's placeholder chunk header (record
    length 2^64 - 1, backfilled only when the chunk closes): the reader
    stops there with everything before the chunk (found by ``tightpack soak``'s
    kill test: the stock stream reader raised OverflowError)."""
    import struct as _struct

    path, _ = demo
    data = path.read_bytes()
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    starts = sorted(c.chunk_start_offset for c in summary.chunk_indexes)
    assert len(starts) >= 2
    full = datasets.read_recording(path)
    body = b"zstd-frame-in-progress" * 50
    # The chunk header after the opcode and length: start and end time, the
    # uncompressed size and CRC, the compression name, the compressed size,
    # all placeholders until the chunk closes.
    header = _struct.pack("<QQQI", 0, 0, 2**64 - 1, 2**32 - 1) + _struct.pack("<I", 4) + b"zstd"
    header += _struct.pack("<Q", 2**64 - 1)
    for start in starts[1:]:
        # killed before the backfill, or between the backfilled record length
        # and the rest of the header (two writes)
        for length in (2**64 - 1, len(header) + len(body)):
            cut = tmp_path / f"open-chunk-{start}-{length}.mcap"
            cut.write_bytes(data[:start] + bytes([0x06]) + _struct.pack("<Q", length) + header + body)
            r = datasets.read_recording(cut)
            assert r.truncated and not r.finished, (start, length)
            assert r.stop_reason, (start, length)
            head = datasets.read_recording(_write(tmp_path / "head.mcap", data[:start]))
            assert [(m.topic, m.sequence) for m in r.messages] == [(m.topic, m.sequence) for m in head.messages]
            assert 0 < len(r.messages) < len(full.messages)


def _write(path: Path, data: bytes) -> Path:
    path.write_bytes(data)
    return path


def test_mcap_episodes_batches(demo, demo_crash):
    (p1, e1), (p2, e2) = demo, demo_crash
    ds = datasets.McapEpisodes([p1, p2], batch_size=5)
    n = len(e1["steps"]) + len(e2["steps"])
    assert len(ds) == -(-n // 5)
    batches = list(ds)
    obs = {k: np.concatenate([b[0][k] for b in batches]) for k in batches[0][0]}
    act = np.concatenate([b[1] for b in batches])
    rew = np.concatenate([b[2] for b in batches])
    done = np.concatenate([b[3] for b in batches])
    assert set(obs) == {"depth_init", "depth_goal", "mask_init", "mask_goal"}
    assert obs["depth_goal"].shape == (n, e1["height"], e1["width"]) and obs["depth_goal"].dtype == np.float32
    assert all(b[1].shape[0] <= 5 for b in batches) and batches[0][1].shape == (5, 3)
    steps = e1["steps"] + e2["steps"]
    np.testing.assert_array_equal(act, np.array([s["action"] for s in steps]))
    np.testing.assert_array_equal(rew, np.array([s["reward"] for s in steps]))
    # done: the terminal reward flag, and the last step of every episode.
    want_done = [s["done"] for s in steps]
    want_done[len(e1["steps"]) - 1] = True
    want_done[-1] = True
    assert done.tolist() == want_done
    # Each action sees the frame logged at its own time (same step).
    for i, s in enumerate(steps):
        for cam in ("init", "goal"):
            assert obs[f"depth_{cam}"][i].astype(np.float64).sum() == pytest.approx(s["depth_sum"][cam], rel=1e-12)
    # Shuffling is a seeded permutation of the same steps.
    sh = list(datasets.McapEpisodes([p1, p2], batch_size=4, shuffle=True, seed=3))
    sh_act = np.concatenate([b[1] for b in sh])
    again = np.concatenate([b[1] for b in datasets.McapEpisodes([p1, p2], batch_size=4, shuffle=True, seed=3)])
    np.testing.assert_array_equal(sh_act, again)
    assert not np.array_equal(sh_act, act)
    assert sorted(map(tuple, sh_act)) == sorted(map(tuple, act))
    dl = list(datasets.McapEpisodes([p1, p2], batch_size=4, drop_last=True))
    assert all(b[1].shape[0] == 4 for b in dl) and len(dl) == n // 4


def test_bad_arguments_are_refused(demo):
    path, _ = demo
    with pytest.raises(ValueError):
        datasets.McapEpisodes([], batch_size=4)
    with pytest.raises(ValueError):
        datasets.McapEpisodes([path], batch_size=0)
    with pytest.raises(ValueError):
        datasets.load_episode(path, cameras=["nonexistent"])


@pytest.fixture(scope="module")
def world_demo(tmp_path_factory):
    out = tmp_path_factory.mktemp("world")
    if shutil.which("cargo") is None:
        pytest.skip("cargo not available to write the demo recording")
    cmd = ["cargo", "run", "-q", "--offline", "-p", "tightpack-env", "--example", "record_demo", "--", str(out), "--world", "--steps", "6"]
    r = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    return out / "world.mcap", json.loads((out / "world_expected.json").read_text())


def test_simulated_world_recording_matches_the_simulator_state(world_demo):
    """A real SimWorld episode: ground-truth poses, rendered depth and state hashes."""
    path, exp = world_demo
    rec = datasets.read_recording(path)
    assert rec.finished and len(rec.messages) == exp["messages"]
    body_tfs = [m for m in rec.topic("/tf") if m.value.transforms[0].child_frame_id == "tool"]
    assert len(body_tfs) == len(exp["steps"])
    for s, tf in zip(exp["steps"], body_tfs):
        assert tf.log_time_ns == s["t_ns"], "log time = world.time_s()"
        by = {t.child_frame_id: t for t in tf.value.transforms}
        assert _pose(by["tool"].translation, by["tool"].rotation) == s["tool"]
        for i, p in enumerate(s["objects"]):
            assert _pose(by[f"object_{i}"].translation, by[f"object_{i}"].rotation) == p
    for cam in ("init", "goal"):
        frames = rec.topic(f"/camera/{cam}/depth")
        assert len(frames) == len(exp["steps"])
        for s, f in zip(exp["steps"], frames):
            img = datasets.depth_image(f.value)
            assert np.isfinite(img).all() and (img >= 0).all()
            assert img.astype(np.float64).sum() == pytest.approx(s["depth_sum"][cam], rel=1e-12)
    # The replay log: a begin record, the commands, and the world's state
    # hashes at the logged ticks (the last one is the final state).
    log = [m.value for m in rec.topic("/replay/log")]
    assert log[0]["op"] == "begin" and log[0]["init"] == "world"
    assert sum(r["op"] == "add_object" for r in log) == exp["num_objects"]
    assert sum(r["op"] == "tool_velocity" for r in log) == len(exp["steps"])
    hashes = [r for r in log if r["op"] == "state_hash"]
    assert hashes[-1]["hash"] == exp["steps"][-1]["state_hash"]
    assert hashes[-1]["tick"] == exp["steps"][-1]["tick"]
    assert all(len(r["hash"]) == 16 for r in hashes)


def test_summary_text(demo, demo_crash):
    text = datasets.summary(demo[0])
    assert "finished (summary and index present)" in text
    assert "seed = 42" in text and "attachment cell.toml" in text
    n = len(demo[1]["steps"])
    assert any(line.split()[:2] == ["/camera/goal/depth", str(n)] for line in text.splitlines())
    crashed = datasets.summary(demo_crash[0])
    assert "NOT finished" in crashed
