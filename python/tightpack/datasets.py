"""Reading tightpack MCAP recordings: every channel, decoded, and behaviour-cloning batches.

A recording (written by ``tightpack_env::record::Recorder``, simulated or real)
holds Foxglove protobuf channels (depth, masks, calibrations, point clouds,
transforms, scene cubes) and ``tightpack.*`` JSON channels (actions, rewards,
primitive events, metrics, the replay log). Protobuf messages are decoded
with the schemas stored in the file (``mcap-protobuf-support``), never with
compiled-in classes, so files from any writer version decode.

Crashed recordings (no summary, truncated last record) are read up to the
last complete record.

Dependencies (pinned in the package): ``mcap==1.6.0``,
``mcap-protobuf-support==0.6.0``, ``protobuf==7.37.0``, ``numpy``.
"""

from __future__ import annotations

import json
import os
import struct
from dataclasses import dataclass, field
from typing import Any, Dict, Iterable, Iterator, List, Optional, Sequence, Tuple, Union

import numpy as np
from mcap import records as mcap_records
from mcap.decoder import DecoderFactory as _McapDecoderFactory
from mcap.exceptions import McapError
from mcap.stream_reader import StreamReader
from mcap_protobuf.decoder import DecoderFactory

PathLike = Union[str, "os.PathLike[str]"]

try:
    from zstandard import ZstdError as _ZstdError
except ImportError:  # zstandard is a dependency of mcap; keep the name defined
    _ZstdError = RuntimeError

#: What the stream reader raises at the first incomplete or damaged record.
#: ``OverflowError``: a chunk the writer had not closed when it was killed
#: still carries the placeholder length 2^64 - 1 (mcap's writer backfills it
#: when the chunk ends), which the stream reader cannot even allocate.
_TRUNCATION_ERRORS = (
    McapError,
    EOFError,
    ValueError,
    OSError,
    struct.error,
    RuntimeError,
    OverflowError,
    MemoryError,
    _ZstdError,
)

#: Name of the metadata record written by the recorder.
METADATA_NAME = "tightpack"


class JsonDecoderFactory(_McapDecoderFactory):
    """An ``mcap`` decoder factory for the ``json`` message encoding (the ``tightpack.*`` channels).

    Use with the stock reader: ``make_reader(f, decoder_factories=[mcap_protobuf.decoder.DecoderFactory(),
    JsonDecoderFactory()])``.
    """

    def decoder_for(self, message_encoding: str, schema: Optional[mcap_records.Schema]):
        if message_encoding != "json":
            return None
        return lambda data: json.loads(data)


@dataclass
class Message:
    """One decoded message."""

    topic: str
    schema_name: str
    encoding: str
    log_time_ns: int
    sequence: int
    #: The decoded payload: a protobuf message (``foxglove.*``) or a dict (JSON).
    value: Any


@dataclass
class Recording:
    """Everything in one recording file, in file order."""

    path: str
    metadata: Dict[str, Dict[str, str]] = field(default_factory=dict)
    attachments: Dict[str, bytes] = field(default_factory=dict)
    schemas: Dict[str, mcap_records.Schema] = field(default_factory=dict)
    messages: List[Message] = field(default_factory=list)
    #: True when the file ends with its summary and footer (a finished file).
    finished: bool = False
    #: True when reading stopped at an incomplete or damaged record (a crash).
    truncated: bool = False
    #: Why reading stopped early (empty for a complete read).
    stop_reason: str = ""

    def topic(self, name: str) -> List[Message]:
        """The messages of one topic, in file order."""
        return [m for m in self.messages if m.topic == name]

    def topics(self) -> List[str]:
        """All topics with at least one message, sorted."""
        return sorted({m.topic for m in self.messages})

    @property
    def meta(self) -> Dict[str, str]:
        """The ``tightpack`` metadata record."""
        if METADATA_NAME not in self.metadata:
            raise KeyError(f"{self.path}: no `{METADATA_NAME}` metadata record")
        return self.metadata[METADATA_NAME]

    def attachment_text(self, name: str) -> str:
        """An attachment (``cell.toml``, ``scenario.toml``) as text."""
        return self.attachments[name].decode("utf-8")


def read_recording(path: PathLike, topics: Optional[Iterable[str]] = None) -> Recording:
    """Reads a recording linearly, decoding every message (or only ``topics``).

    Protobuf payloads are decoded with the FileDescriptorSet stored in the
    file; JSON payloads with :func:`json.loads`. A crashed file is read up to
    its last complete record (``truncated`` is then True).
    """
    wanted = None if topics is None else set(topics)
    rec = Recording(path=os.fspath(path))
    factory = DecoderFactory()
    schemas: Dict[int, mcap_records.Schema] = {}
    channels: Dict[int, mcap_records.Channel] = {}
    decoders: Dict[int, Any] = {}
    saw_data_end = False
    saw_footer = False
    with open(path, "rb") as f:
        reader = StreamReader(f, skip_magic=False, emit_chunks=False, validate_crcs=True)
        records = iter(reader.records)
        while True:
            try:
                r = next(records)
            except StopIteration:
                break
            except _TRUNCATION_ERRORS as e:
                # The stream reader raises on the first incomplete or damaged
                # record of a crashed file (EndOfFile, struct errors, zstd
                # frame errors); everything before it is kept.
                rec.truncated = True
                rec.stop_reason = f"{type(e).__name__}: {e}"
                if isinstance(e, OverflowError):
                    rec.stop_reason = f"a chunk the writer had not finished (placeholder size 2^64 - 1): {e}"
                break
            if isinstance(r, mcap_records.Schema):
                schemas[r.id] = r
                rec.schemas[r.name] = r
            elif isinstance(r, mcap_records.Channel):
                channels[r.id] = r
            elif isinstance(r, mcap_records.Message):
                if saw_data_end:
                    continue
                ch = channels.get(r.channel_id)
                if ch is None:
                    rec.truncated = True
                    break
                if wanted is not None and ch.topic not in wanted:
                    continue
                schema = schemas.get(ch.schema_id)
                rec.messages.append(
                    Message(
                        topic=ch.topic,
                        schema_name=schema.name if schema else "",
                        encoding=ch.message_encoding,
                        log_time_ns=r.log_time,
                        sequence=r.sequence,
                        value=_decode(factory, decoders, ch, schema, r.data),
                    )
                )
            elif isinstance(r, mcap_records.Metadata) and not saw_data_end:
                rec.metadata[r.name] = dict(r.metadata)
            elif isinstance(r, mcap_records.Attachment) and not saw_data_end:
                rec.attachments[r.name] = bytes(r.data)
            elif isinstance(r, mcap_records.DataEnd):
                saw_data_end = True
            elif isinstance(r, mcap_records.Footer):
                saw_footer = True
    rec.finished = saw_data_end and saw_footer and not rec.truncated
    return rec


def _decode(factory, decoders, ch, schema, data: bytes) -> Any:
    if ch.message_encoding == "json":
        return json.loads(data)
    if ch.id not in decoders:
        dec = factory.decoder_for(ch.message_encoding, schema)
        if dec is None:
            raise ValueError(f"no decoder for {ch.topic} ({ch.message_encoding})")
        decoders[ch.id] = dec
    return decoders[ch.id](data)


def depth_image(msg: Any, depth_unit_m: Optional[float] = None) -> np.ndarray:
    """A decoded ``foxglove.RawImage`` depth message as an (H, W) float32 array in metres.

    ``32FC1`` is metres already; ``16UC1`` is multiplied by ``depth_unit_m``
    (the recording's ``depth_unit_m`` metadata). 0 means no return.
    """
    h, w = int(msg.height), int(msg.width)
    if msg.encoding == "32FC1":
        img = _rows(msg, "<f4", 4)
    elif msg.encoding == "16UC1":
        if depth_unit_m is None or not depth_unit_m > 0:
            raise ValueError("16UC1 depth needs depth_unit_m > 0")
        img = _rows(msg, "<u2", 2).astype(np.float32) * np.float32(depth_unit_m)
    else:
        raise ValueError(f"not a depth encoding: {msg.encoding}")
    assert img.shape == (h, w)
    return img


def mask_image(msg: Any) -> np.ndarray:
    """A decoded ``mono16`` instance-mask ``RawImage`` as an (H, W) uint16 array."""
    if msg.encoding != "mono16":
        raise ValueError(f"not a mask encoding: {msg.encoding}")
    return _rows(msg, "<u2", 2)


def _rows(msg: Any, dtype: str, bpp: int) -> np.ndarray:
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    buf = np.frombuffer(bytes(msg.data), dtype=np.uint8)
    if step < w * bpp or buf.size < step * h:
        raise ValueError(f"image {w}x{h} step {step} has {buf.size} bytes")
    rows = buf[: step * h].reshape(h, step)[:, : w * bpp]
    return np.ascontiguousarray(rows).view(dtype).reshape(h, w).copy()


def point_cloud(msg: Any) -> Tuple[np.ndarray, np.ndarray]:
    """A decoded ``foxglove.PointCloud`` as (N, 3) float32 points and (N,) uint16 instance ids."""
    offsets = {f.name: f.offset for f in msg.fields}
    stride = int(msg.point_stride)
    dt = np.dtype(
        {
            "names": ["x", "y", "z", "instance"],
            "formats": ["<f4", "<f4", "<f4", "<u2"],
            "offsets": [offsets["x"], offsets["y"], offsets["z"], offsets["instance"]],
            "itemsize": stride,
        }
    )
    a = np.frombuffer(bytes(msg.data), dtype=dt)
    pts = np.stack([a["x"], a["y"], a["z"]], axis=1).astype(np.float32)
    return pts, a["instance"].astype(np.uint16)


def pose_of(translation: Any, rotation: Any) -> np.ndarray:
    """A translation + quaternion as a (7,) float64 array ``[x, y, z, qx, qy, qz, qw]``."""
    t, q = translation, rotation
    return np.array([t.x, t.y, t.z, q.x, q.y, q.z, q.w], dtype=np.float64)


@dataclass
class Episode:
    """One recording as aligned per-step arrays (for behaviour cloning)."""

    path: str
    #: Per camera: (T, H, W) float32 depth (m) of the latest frame at or before each action.
    depth: Dict[str, np.ndarray]
    #: Per camera: (T, H, W) uint16 instance masks, aligned like ``depth``.
    mask: Dict[str, np.ndarray]
    #: (T, A) float64 action vectors.
    action: np.ndarray
    #: (T,) float64 rewards (0 where a step has no reward message).
    reward: np.ndarray
    #: (T,) bool: terminated or truncated, and always True on the last step.
    done: np.ndarray
    #: (T,) int64 step indices from the action messages.
    step: np.ndarray
    #: Rollout recordings (``record_dir`` of the gym envs): per observation
    #: field, (T, *shape) arrays of the observation each action answered,
    #: exactly as the env returned them (dtype of the field). Empty for
    #: scripted-pipeline recordings (those use ``depth`` / ``mask``).
    observation: Dict[str, np.ndarray] = field(default_factory=dict)
    #: Rollout recordings: the observation after the last recorded step
    #: (the terminal one when the episode ended), or None.
    final_observation: Optional[Dict[str, np.ndarray]] = None
    #: Rollout recordings: (T,) float64 per reward term (``info["reward/<term>"]``).
    reward_terms: Dict[str, np.ndarray] = field(default_factory=dict)
    #: Rollout recordings: (T,) bool terminated / truncated as recorded.
    terminated: Optional[np.ndarray] = None
    truncated: Optional[np.ndarray] = None


#: ``recording_kind`` metadata of rollout recordings (gym envs with ``record_dir``).
ROLLOUT_KIND = "rollout"


def raw_image_array(msg: Any) -> np.ndarray:
    """A decoded ``foxglove.RawImage`` (``mono8``, ``mono16``, ``16UC1``, ``32FC1``) as an (H, W) array of its dtype."""
    kinds = {"mono8": ("u1", 1), "mono16": ("<u2", 2), "16UC1": ("<u2", 2), "32FC1": ("<f4", 4)}
    if msg.encoding not in kinds:
        raise ValueError(f"unsupported image encoding: {msg.encoding}")
    dt, bpp = kinds[msg.encoding]
    return _rows(msg, dt, bpp)


def _load_rollout(rec: Recording) -> Episode:
    meta = rec.meta
    spec = json.loads(meta["obs_spec"])
    images = {f["name"]: rec.topic(f"/observation/{f['name']}") for f in spec if f["is_image"]}
    obs: Dict[int, Dict[str, np.ndarray]] = {}
    for j, m in enumerate(rec.topic("/observation")):
        o: Dict[str, np.ndarray] = {}
        for f in spec:
            name, dt, shape = f["name"], np.dtype(f["dtype"]), tuple(f["shape"])
            if f["is_image"]:
                if j >= len(images[name]):
                    break  # a crashed file: the images of the last observation are missing
                o[name] = raw_image_array(images[name][j].value).astype(dt, copy=False).reshape(shape)
            else:
                # float32 values are stored as their exact float64 widening
                o[name] = np.asarray(m.value["fields"][name], dtype=np.float64).astype(dt).reshape(shape)
        if len(o) == len(spec):
            obs[int(m.value["step"])] = o
    rewards = {int(m.value["step"]): m.value for m in rec.topic("/reward")}
    steps = [int(a.value["step"]) for a in rec.topic("/action")]
    acts = {int(a.value["step"]): a.value for a in rec.topic("/action")}
    steps = [k for k in steps if k in obs]
    names = [f["name"] for f in spec]
    term_names = sorted({t for r in rewards.values() for t in r["terms"]})
    act = [np.asarray(acts[k]["vector"], dtype=np.float64) for k in steps]
    rew = [float(rewards[k]["reward"]) if k in rewards else 0.0 for k in steps]
    term = [bool(rewards[k]["terminated"]) if k in rewards else False for k in steps]
    trunc = [bool(rewards[k]["truncated"]) if k in rewards else False for k in steps]
    done = [a or b for a, b in zip(term, trunc)]
    if done:
        done[-1] = True
    n_act = len(json.loads(meta.get("action_names", "[]")))
    observation = {
        n: (
            np.stack([obs[k][n] for k in steps])
            if steps
            else np.zeros((0, *f["shape"]), dtype=np.dtype(f["dtype"]))
        )
        for n, f in zip(names, spec)
    }
    last = steps[-1] + 1 if steps else 0
    return Episode(
        path=rec.path,
        depth={},
        mask={},
        action=np.stack(act) if act else np.zeros((0, n_act)),
        reward=np.asarray(rew, dtype=np.float64),
        done=np.asarray(done, dtype=bool),
        step=np.asarray(steps, dtype=np.int64),
        observation=observation,
        final_observation=obs.get(last),
        reward_terms={
            t: np.asarray([float(rewards[k]["terms"].get(t, 0.0)) if k in rewards else 0.0 for k in steps])
            for t in term_names
        },
        terminated=np.asarray(term, dtype=bool),
        truncated=np.asarray(trunc, dtype=bool),
    )


def load_episode(path: PathLike, cameras: Optional[Sequence[str]] = None) -> Episode:
    """Aligns one recording's actions with the latest depth frame of each camera.

    Rollout recordings (gym envs with ``record_dir``, metadata
    ``recording_kind = rollout``) are aligned by step instead: step ``k``
    pairs observation ``k`` (the one action ``k`` answered) with action,
    reward, terms and done flags of step ``k``, all exactly as the env
    returned them; ``cameras`` is ignored for them.

    Step ``k`` pairs the ``/action`` message of step ``k`` with, per camera,
    the last ``/camera/{name}/depth`` (and mask) frame whose log time is at or
    before the action's, and with the ``/reward`` message of step ``k``.
    Steps before a camera's first frame are dropped.
    """
    rec = read_recording(path)
    meta = rec.metadata.get(METADATA_NAME, {})
    if meta.get("recording_kind") == ROLLOUT_KIND:
        return _load_rollout(rec)
    unit = float(meta["depth_unit_m"]) if "depth_unit_m" in meta else None
    if cameras is None:
        cameras = sorted(
            t.split("/")[2] for t in rec.topics() if t.startswith("/camera/") and t.endswith("/depth")
        )
    frames: Dict[str, List[Tuple[int, Any, Any]]] = {}
    for cam in cameras:
        depths = rec.topic(f"/camera/{cam}/depth")
        masks = {m.log_time_ns: m.value for m in rec.topic(f"/camera/{cam}/mask")}
        if not depths:
            raise ValueError(f"{path}: no depth frames from camera `{cam}`")
        frames[cam] = [(m.log_time_ns, m.value, masks.get(m.log_time_ns)) for m in depths]
    rewards = {int(m.value["step"]): m.value for m in rec.topic("/reward")}
    actions = rec.topic("/action")
    rows = []
    for a in actions:
        picked = {}
        for cam, fr in frames.items():
            latest = None
            for t, d, mk in fr:
                if t <= a.log_time_ns:
                    latest = (d, mk)
                else:
                    break
            if latest is None:
                break
            picked[cam] = latest
        if len(picked) == len(frames):
            rows.append((a, picked))
    depth = {c: [] for c in frames}
    mask = {c: [] for c in frames}
    act, rew, done, step = [], [], [], []
    for a, picked in rows:
        k = int(a.value["step"])
        for cam, (d, mk) in picked.items():
            depth[cam].append(depth_image(d, unit))
            mask[cam].append(mask_image(mk) if mk is not None else np.zeros((d.height, d.width), np.uint16))
        act.append(np.asarray(a.value["vector"], dtype=np.float64))
        r = rewards.get(k)
        rew.append(float(r["reward"]) if r else 0.0)
        done.append(bool(r and (r["terminated"] or r["truncated"])))
        step.append(k)
    if done:
        done[-1] = True
    if act and len({v.shape for v in act}) != 1:
        raise ValueError(f"{path}: action vectors of different lengths")
    n_act = act[0].shape[0] if act else 0
    return Episode(
        path=os.fspath(path),
        depth={c: np.stack(v) if v else np.zeros((0, 0, 0), np.float32) for c, v in depth.items()},
        mask={c: np.stack(v) if v else np.zeros((0, 0, 0), np.uint16) for c, v in mask.items()},
        action=np.stack(act) if act else np.zeros((0, n_act)),
        reward=np.asarray(rew, dtype=np.float64),
        done=np.asarray(done, dtype=bool),
        step=np.asarray(step, dtype=np.int64),
    )


Batch = Tuple[Dict[str, np.ndarray], np.ndarray, np.ndarray, np.ndarray]


class McapEpisodes:
    """Behaviour-cloning batches ``(observation, action, reward, done)`` from recordings.

    ``observation`` is a dict ``{"depth_<camera>": (B, H, W) float32 metres,
    "mask_<camera>": (B, H, W) uint16}`` for scripted-pipeline recordings,
    and the env's own observation dict ``{field: (B, *shape) array of the
    field's dtype}`` for rollout recordings (``record_dir`` of the gym envs;
    all paths must then be rollouts of one env id and options); ``action`` (B, A) float64, ``reward``
    (B,) float64, ``done`` (B,) bool. Steps are taken in file and step order,
    or shuffled with a seeded generator (``shuffle=True``); the last batch
    may be smaller unless ``drop_last``.
    """

    def __init__(
        self,
        paths: Union[PathLike, Iterable[PathLike]],
        batch_size: int = 32,
        cameras: Optional[Sequence[str]] = None,
        shuffle: bool = False,
        seed: int = 0,
        drop_last: bool = False,
    ) -> None:
        if isinstance(paths, (str, os.PathLike)):
            paths = [paths]
        self.paths = [os.fspath(p) for p in paths]
        if not self.paths:
            raise ValueError("McapEpisodes needs at least one recording")
        if batch_size < 1:
            raise ValueError(f"batch_size must be >= 1, got {batch_size}")
        self.batch_size = batch_size
        self.cameras = list(cameras) if cameras is not None else None
        self.shuffle = shuffle
        self.seed = seed
        self.drop_last = drop_last
        self._episodes: Optional[List[Episode]] = None

    def episodes(self) -> List[Episode]:
        """All episodes (loaded once, then cached)."""
        if self._episodes is None:
            self._episodes = [load_episode(p, self.cameras) for p in self.paths]
            keys = [tuple(sorted(e.depth)) for e in self._episodes]
            if len(set(keys)) > 1:
                raise ValueError(f"recordings have different cameras: {sorted(set(keys))}")
        return self._episodes

    def arrays(self) -> Batch:
        """All steps of all episodes concatenated (one big batch)."""
        eps = [e for e in self.episodes() if e.action.shape[0] > 0]
        if not eps:
            raise ValueError("the recordings hold no aligned steps")
        obs: Dict[str, np.ndarray] = {}
        rollouts = {bool(e.observation) for e in eps}
        if len(rollouts) > 1:
            raise ValueError("rollout and scripted-pipeline recordings cannot be mixed in one McapEpisodes")
        if rollouts == {True}:
            for name in eps[0].observation:
                shapes = {(e.observation[name].shape[1:], e.observation[name].dtype) for e in eps if name in e.observation}
                if len(shapes) != 1 or any(name not in e.observation for e in eps):
                    raise ValueError(f"observation field `{name}` differs between recordings: {sorted(map(str, shapes))}")
                obs[name] = np.concatenate([e.observation[name] for e in eps])
        for cam in eps[0].depth:
            shapes = {e.depth[cam].shape[1:] for e in eps}
            if len(shapes) != 1:
                raise ValueError(f"camera `{cam}` has different image sizes: {sorted(shapes)}")
            obs[f"depth_{cam}"] = np.concatenate([e.depth[cam] for e in eps])
            obs[f"mask_{cam}"] = np.concatenate([e.mask[cam] for e in eps])
        return (
            obs,
            np.concatenate([e.action for e in eps]),
            np.concatenate([e.reward for e in eps]),
            np.concatenate([e.done for e in eps]),
        )

    def __len__(self) -> int:
        """Number of batches per pass."""
        n = sum(e.action.shape[0] for e in self.episodes())
        return n // self.batch_size if self.drop_last else -(-n // self.batch_size)

    def __iter__(self) -> Iterator[Batch]:
        obs, act, rew, done = self.arrays()
        n = act.shape[0]
        order = np.arange(n)
        if self.shuffle:
            order = np.random.default_rng(self.seed).permutation(n)
        for start in range(0, n, self.batch_size):
            idx = order[start : start + self.batch_size]
            if self.drop_last and idx.size < self.batch_size:
                break
            yield ({k: v[idx] for k, v in obs.items()}, act[idx], rew[idx], done[idx])


def summary(path: PathLike) -> str:
    """A human-readable summary of a recording (what ``tightpack replay FILE --summary`` prints).

    Pure Python (no bindings needed): state (finished / crashed), metadata,
    attachments and per-topic message counts, schemas and time ranges.
    """
    rec = read_recording(path)
    if rec.finished:
        state = "finished (summary and index present)"
    elif rec.truncated:
        state = f"NOT finished: read up to the last complete record ({rec.stop_reason})"
    else:
        state = "NOT finished: no summary"
    lines = [f"{rec.path}", f"  size: {os.path.getsize(rec.path)} bytes, {state}"]
    for name, kv in sorted(rec.metadata.items()):
        lines.append(f"  metadata `{name}`:")
        lines.extend(f"    {k} = {v}" for k, v in sorted(kv.items()))
    for name, data in sorted(rec.attachments.items()):
        lines.append(f"  attachment {name} ({len(data)} bytes)")
    lines.append(f"  {len(rec.messages)} messages:")
    per: Dict[str, List[Message]] = {}
    for m in rec.messages:
        per.setdefault(m.topic, []).append(m)
    for topic, ms in sorted(per.items()):
        t0 = min(m.log_time_ns for m in ms) * 1e-9
        t1 = max(m.log_time_ns for m in ms) * 1e-9
        lines.append(f"    {topic:<28} {len(ms):>6} msgs  {ms[0].schema_name:<28} t = {t0:.3f} .. {t1:.3f} s")
    return "\n".join(lines)
