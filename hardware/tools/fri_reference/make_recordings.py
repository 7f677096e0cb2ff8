#!/usr/bin/env python3
"""Make FRI 1.15 conformance recordings with KUKA's official client.

A robot side written here (not reactive: its content does not depend on the
replies, which the official client's behaviour does not need) produces the
monitoring datagrams of a few sessions covering what the shared fixtures
lack; ``probe_client`` (``build.sh``: the official SDK's ``ClientApplication``
and ``LBRClient`` with the fixtures' probe application) answers them; this
script writes each session in the fixture format (``hardware/tests/fixtures/
README.md``): ``NNNN_robot_to_client.bin`` / ``NNNN_client_to_robot.bin`` and
``index.json`` with ``decoded`` and the official client's ``client_step``.

Usage::

    bash hardware/tools/fri_reference/build.sh SDK_DIR /tmp/probe_client
    python3 hardware/tools/fri_reference/make_recordings.py /tmp/probe_client hardware/tests/fixtures
    # the harness itself against the shared fixtures (recorded over UDP):
    python3 hardware/tools/fri_reference/make_recordings.py --check /tmp/probe_client shared/fixtures/fri-1.15

Only the standard library. The sessions (``SESSIONS``) are deterministic:
rerunning writes the same bytes.
"""

from __future__ import annotations

import json
import math
import random
import shutil
import struct
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

MONITOR_ID = 0x245142
COMMAND_ID = 0x34001
STATES = ["IDLE", "MONITORING_WAIT", "MONITORING_READY", "COMMANDING_WAIT", "COMMANDING_ACTIVE"]

# message name -> field name -> (number, kind, sub-message)
SCHEMA: dict[str, dict[str, tuple[int, str, str | None]]] = {
    "FRIMonitoringMessage": {
        "header": (1, "msg", "MessageHeader"),
        "robotInfo": (2, "msg", "RobotInfo"),
        "monitorData": (3, "msg", "MessageMonitorData"),
        "connectionInfo": (4, "msg", "ConnectionInfo"),
        "ipoData": (5, "msg", "MessageIpoData"),
        "requestedTransformations": (6, "msg", "Transformation"),
        "endOfMessageData": (15, "msg", "MessageEndOf"),
    },
    "FRICommandMessage": {
        "header": (1, "msg", "MessageHeader"),
        "commandData": (2, "msg", "MessageCommandData"),
        "endOfMessageData": (15, "msg", "MessageEndOf"),
    },
    "MessageHeader": {
        "messageIdentifier": (1, "varint", None),
        "sequenceCounter": (2, "varint", None),
        "reflectedSequenceCounter": (3, "varint", None),
    },
    "RobotInfo": {
        "numberOfJoints": (1, "varint", None),
        "safetyState": (2, "varint", None),
        "driveState": (5, "varint", None),
        "operationMode": (6, "varint", None),
        "controlMode": (7, "varint", None),
    },
    "MessageMonitorData": {
        "measuredJointPosition": (1, "msg", "JointValues"),
        "measuredTorque": (2, "msg", "JointValues"),
        "commandedJointPosition": (3, "msg", "JointValues"),
        "commandedTorque": (4, "msg", "JointValues"),
        "externalTorque": (5, "msg", "JointValues"),
        "readIORequest": (8, "msg", "FriIOValue"),
        "timestamp": (15, "msg", "TimeStamp"),
    },
    "ConnectionInfo": {
        "sessionState": (1, "varint", None),
        "quality": (2, "varint", None),
        "sendPeriod": (3, "varint", None),
        "receiveMultiplier": (4, "varint", None),
    },
    "MessageIpoData": {
        "jointPosition": (1, "msg", "JointValues"),
        "clientCommandMode": (10, "varint", None),
        "overlayType": (11, "varint", None),
        "trackingPerformance": (12, "double", None),
    },
    "MessageCommandData": {
        "jointPosition": (1, "msg", "JointValues"),
        "cartesianWrenchFeedForward": (2, "msg", "CartesianVector"),
        "jointTorque": (3, "msg", "JointValues"),
        "commandedTransformations": (4, "msg", "Transformation"),
        "writeIORequest": (5, "msg", "FriIOValue"),
    },
    "MessageEndOf": {"messageLength": (1, "varint", None), "messageChecksum": (2, "msg", "Checksum")},
    "Checksum": {"crc32": (1, "varint", None)},
    "JointValues": {"value": (1, "double", None)},
    "CartesianVector": {"element": (1, "double", None)},
    "TimeStamp": {"sec": (1, "varint", None), "nanosec": (2, "varint", None)},
    "Transformation": {
        "name": (1, "string", None),
        "matrix": (2, "double", None),
        "timestamp": (3, "msg", "TimeStamp"),
    },
    "FriIOValue": {
        "name": (1, "string", None),
        "type": (2, "varint", None),
        "direction": (3, "varint", None),
        "digitalValue": (4, "varint", None),
        "analogValue": (5, "double", None),
    },
}


def varint(v: int) -> bytes:
    if v < 0:
        v += 1 << 64
    out = bytearray()
    while True:
        b = v & 0x7F
        v >>= 7
        if v:
            out.append(b | 0x80)
        else:
            out.append(b)
            return bytes(out)


def key(num: int, wt: int) -> bytes:
    return varint((num << 3) | wt)


def encode(msg: str, value: dict[str, Any], packed: frozenset[str] = frozenset()) -> bytes:
    """Canonical proto2 encoding (ascending field numbers, unpacked repeated
    fields) except the repeated fields named ``Message.field`` in ``packed``."""
    out = bytearray()
    fields = SCHEMA[msg]
    for name, (num, kind, sub) in sorted(fields.items(), key=lambda kv: kv[1][0]):
        if name not in value:
            continue
        v = value[name]
        items = v if isinstance(v, list) else [v]
        if f"{msg}.{name}" in packed and kind in ("double", "varint"):
            body = b"".join(struct.pack("<d", x) if kind == "double" else varint(int(x)) for x in items)
            out += key(num, 2) + varint(len(body)) + body
            continue
        for x in items:
            if kind == "varint":
                out += key(num, 0) + varint(int(x))
            elif kind == "double":
                out += key(num, 1) + struct.pack("<d", float(x))
            elif kind == "string":
                b = x.encode()
                out += key(num, 2) + varint(len(b)) + b
            else:
                b = encode(sub, x, packed)  # type: ignore[arg-type]
                out += key(num, 2) + varint(len(b)) + b
    return bytes(out)


def _read_varint(b: bytes, i: int) -> tuple[int, int]:
    v = shift = 0
    while True:
        c = b[i]
        i += 1
        v |= (c & 0x7F) << shift
        shift += 7
        if not c & 0x80:
            return v, i


REPEATED = {
    "RobotInfo.driveState",
    "JointValues.value",
    "CartesianVector.element",
    "Transformation.matrix",
    "MessageMonitorData.readIORequest",
    "MessageCommandData.writeIORequest",
    "MessageCommandData.commandedTransformations",
    "FRIMonitoringMessage.requestedTransformations",
}


def decode(msg: str, b: bytes) -> dict[str, Any]:
    """Decode (packed or not); unknown fields are skipped."""
    by_num = {num: (name, kind, sub) for name, (num, kind, sub) in SCHEMA[msg].items()}
    out: dict[str, Any] = {}
    i = 0
    while i < len(b):
        k, i = _read_varint(b, i)
        num, wt = k >> 3, k & 7
        if wt == 0:
            raw, i = _read_varint(b, i)
            vals: list[Any] = [raw]
        elif wt == 1:
            vals = [struct.unpack_from("<d", b, i)[0]]
            i += 8
        elif wt == 2:
            n, i = _read_varint(b, i)
            chunk = b[i : i + n]
            i += n
            vals = [chunk]
        elif wt == 5:
            vals = [None]
            i += 4
        else:
            raise ValueError(f"wire type {wt}")
        if num not in by_num:
            continue
        name, kind, sub = by_num[num]
        decoded: list[Any] = []
        for v in vals:
            if kind == "msg":
                decoded.append(decode(sub, v))  # type: ignore[arg-type]
            elif kind == "string":
                decoded.append(v.decode())
            elif wt == 2:  # packed
                j = 0
                while j < len(v):
                    if kind == "double":
                        decoded.append(struct.unpack_from("<d", v, j)[0])
                        j += 8
                    else:
                        x, j = _read_varint(v, j)
                        decoded.append(x)
            else:
                decoded.append(v)
        if f"{msg}.{name}" in REPEATED:
            out.setdefault(name, []).extend(decoded)
        else:
            out[name] = decoded[-1]
    return out


# ------------------------------------------------------------------ robot


IOS = [
    ("Suction.VacuumOn", 0, 1),
    ("Part.Present", 0, 0),
    ("Conveyor.SpeedStep", 1, 1),
    ("Gripper.Opening", 2, 1),
    ("Vacuum.Pressure", 2, 0),
]

PROBE = {
    "monitor": "SDK default: setJointPosition(monitorData.commandedJointPosition)",
    "waitForCommand": "SDK default: setJointPosition(ipoData.jointPosition)",
    "command": "q = ipoData.jointPosition; t = k * (sendPeriod * 0.001); q[0] += A1 * sin(2.0 * PI * F1 * t); "
    "q[3] += A4 * sin(2.0 * PI * F4 * t); setJointPosition(q); then the io_events whose k matches, in list order; "
    "k += 1. k counts command() calls and is reset to 0 on every transition into COMMANDING_ACTIVE. command() is "
    "not called for packets the client rejects.",
    "A1": 0.05,
    "F1": 1.25,
    "A4": 0.08,
    "F4": 2.0,
    "io_events": [
        {"k": 15, "kind": "setBooleanIOValue", "name": "Suction.VacuumOn", "value": True},
        {"k": 40, "kind": "setDigitalIOValue", "name": "Conveyor.SpeedStep", "value": 3},
        {"k": 60, "kind": "setAnalogIOValue", "name": "Gripper.Opening", "value": 0.025},
        {"k": 60, "kind": "setDigitalIOValue", "name": "Conveyor.SpeedStep", "value": 4},
        {"k": 85, "kind": "setBooleanIOValue", "name": "Suction.VacuumOn", "value": False},
        {"k": 100, "kind": "setDigitalIOValue", "name": "Conveyor.SpeedStep", "value": 0},
    ],
    "application_loop": "keeps calling step() after it returns false (the SDK examples would quit there)",
}


class Robot:
    """The robot side: a joint path drifting per packet, synthetic torques,
    the IOs of the shared fixtures, a uint32 sequence counter."""

    def __init__(self, seed: int, seq_start: int, send_period_ms: int, receive_multiplier: int | None):
        self.rng = random.Random(seed)
        self.seq = seq_start
        self.period = send_period_ms
        self.rm = receive_multiplier
        self.q = [0.1, 0.6, -0.05, -1.3, 0.02, 1.1, 0.3]
        self.t_ns = 0
        self.safety = 0

    def message(self, state: int, **over: Any) -> dict[str, Any]:
        for j, d in ((2, 4e-05), (4, -2.5e-05)):
            self.q[j] = round(self.q[j] + d, 12)
        q = list(self.q)
        meas = [round(x + self.rng.uniform(-3e-6, 3e-6), 8) for x in q]
        tau = [round(self.rng.uniform(-1, 40), 3) for _ in q]
        drives = [2] * 7 if self.safety == 0 else [1, 1, 0, 0, 0, 0, 0]
        m: dict[str, Any] = {
            "header": {"messageIdentifier": MONITOR_ID, "sequenceCounter": self.seq, "reflectedSequenceCounter": 0},
            "robotInfo": {
                "numberOfJoints": 7,
                "safetyState": self.safety,
                "driveState": drives,
                "operationMode": 2,
                "controlMode": 0,
            },
            "monitorData": {
                "measuredJointPosition": {"value": meas},
                "measuredTorque": {"value": tau},
                "commandedJointPosition": {"value": q},
                "commandedTorque": {"value": tau},
                "externalTorque": {"value": [round(self.rng.uniform(-0.1, 0.1), 3) for _ in q]},
                "readIORequest": [
                    dict(
                        {"name": n, "type": t, "direction": d},
                        **({"analogValue": 0.0025 if n == "Vacuum.Pressure" else 0.0} if t == 2 else {"digitalValue": 0}),
                    )
                    for n, t, d in IOS
                ],
                "timestamp": {"sec": 1702468800 + self.t_ns // 10**9, "nanosec": self.t_ns % 10**9},
            },
            "connectionInfo": {"sessionState": state, "quality": 3 if state else 0, "sendPeriod": self.period},
        }
        if self.rm is not None:
            m["connectionInfo"]["receiveMultiplier"] = self.rm
        if state >= 3:
            m["ipoData"] = {
                "jointPosition": {"value": q},
                "clientCommandMode": 1,
                "overlayType": 1,
                "trackingPerformance": 1.0,
            }
        self.seq = (self.seq + 1) % 2**32
        self.t_ns += self.period * 10**6
        for k, v in over.items():
            if v is None:
                m.pop(k, None)
            else:
                m[k] = v
        return m


def lifecycle(r: Robot, counts: dict[str, int]) -> list[tuple[str, Any, str]]:
    """(case, message or bytes, note) for one session walking every state."""
    out = []
    for st in range(5):
        for _ in range(counts[STATES[st]]):
            out.append(("", r.message(st), ""))
    for _ in range(counts.get("after", 6)):
        out.append(("", r.message(2), "back to MONITORING_READY"))
    for _ in range(3):
        out.append(("", r.message(0), "session closed"))
    return out


def session_rm2() -> tuple[dict[str, Any], list[tuple[str, Any, str]]]:
    """receiveMultiplier 2, a 2 ms period, the robot counter wrapping during
    COMMANDING_ACTIVE; with the multiplier, some IO writes fall on steps
    whose reply is dropped."""
    r = Robot(seed=2002, seq_start=2**32 - 60, send_period_ms=2, receive_multiplier=2)
    plan = lifecycle(r, {"IDLE": 3, "MONITORING_WAIT": 9, "MONITORING_READY": 12, "COMMANDING_WAIT": 7,
                         "COMMANDING_ACTIVE": 121, "after": 9})  # fmt: skip
    run = {"name": "rm2-2ms-wrap", "seed": 2002, "send_period_ms": 2, "receive_multiplier": 2,
           "robot_sequence_start": 2**32 - 60, "note": "receiveMultiplier 2; the robot's sequenceCounter wraps "
           "from 4294967295 to 0 in COMMANDING_ACTIVE; IO writes at odd and even steps (some dropped with the reply)"}  # fmt: skip
    return run, plan


def session_malformed() -> tuple[dict[str, Any], list[tuple[str, Any, str]]]:
    """Malformed, foreign and odd datagrams among well-formed ones in every state."""
    r = Robot(seed=3003, seq_start=1000, send_period_ms=5, receive_multiplier=1)
    plan: list[tuple[str, Any, str]] = []

    def ok(st: int, n: int = 1) -> None:
        for _ in range(n):
            plan.append(("", r.message(st), ""))

    ok(0, 2)
    ok(1, 3)
    good = encode("FRIMonitoringMessage", r.message(2))
    plan.append(("truncated", good[: len(good) // 2], "a datagram cut in half"))
    plan.append(("truncated_1", good[:1], "one byte"))
    plan.append(("garbage", bytes(random.Random(7).randrange(256) for _ in range(64)), "random bytes"))
    m = r.message(2)
    m["header"] = dict(m["header"], messageIdentifier=0x34001)
    plan.append(("wrong_id", m, "the command message's identifier"))
    m = r.message(2)
    m["header"] = {"messageIdentifier": MONITOR_ID, "reflectedSequenceCounter": 0}
    plan.append(("missing_sequence_counter", m, "header.sequenceCounter (required) absent"))
    plan.append(("missing_header", r.message(2, header=None), "header (required) absent"))
    ok(2, 2)
    plan.append(("no_monitor_data", r.message(2, monitorData=None), "monitorData (optional) absent"))
    ok(2)
    plan.append(("no_connection_info", r.message(2, connectionInfo=None), "connectionInfo absent: counts as IDLE"))
    ok(2, 2)
    m = r.message(2)
    plan.append(("packed", ("packed", m), "every repeated double and enum packed"))
    m = r.message(2)
    plan.append(("unknown_fields", ("unknown", m), "unknown fields at the top level and in monitorData"))
    m = r.message(2)
    m["header"] = dict(m["header"], sequenceCounter=990)
    plan.append(("counter_backwards", m, "sequenceCounter goes back by 10"))
    m = r.message(2)
    m["header"] = dict(m["header"], sequenceCounter=990)
    plan.append(("counter_repeat", m, "the same sequenceCounter again"))
    m = r.message(2)
    m["connectionInfo"] = {k: v for k, v in m["connectionInfo"].items() if k != "receiveMultiplier"}
    plan.append(("no_receive_multiplier", m, "receiveMultiplier absent (counts as 0)"))
    m = r.message(2)
    m["monitorData"]["commandedJointPosition"] = {"value": m["monitorData"]["commandedJointPosition"]["value"][:6]}
    plan.append(("six_joints", m, "commandedJointPosition with 6 values"))
    m = r.message(2)
    m["monitorData"]["commandedJointPosition"] = {"value": m["monitorData"]["commandedJointPosition"]["value"] + [0.5]}
    plan.append(("eight_joints", m, "commandedJointPosition with 8 values"))
    ok(2, 2)
    ok(3, 4)
    ok(4, 20)
    plan.append(("truncated_active", encode("FRIMonitoringMessage", r.message(4))[:40], "cut, in COMMANDING_ACTIVE"))
    ok(4, 3)
    plan.append(("no_ipo_active", r.message(4, ipoData=None), "COMMANDING_ACTIVE without ipoData"))
    ok(4, 3)
    plan.append(("empty", b"", "a zero-length datagram"))
    ok(4, 3)
    ok(2, 3)
    ok(0, 2)
    run = {"name": "malformed", "seed": 3003, "send_period_ms": 5, "receive_multiplier": 1, "robot_sequence_start": 1000,
           "note": "rejected, optional-field, packed, unknown-field and counter cases among well-formed datagrams"}  # fmt: skip
    return run, plan


def session_safety_active() -> tuple[dict[str, Any], list[tuple[str, Any, str]]]:
    """A safety stop during COMMANDING_ACTIVE (the project's deliberate
    difference: it brakes and holds), then back to normal."""
    r = Robot(seed=4004, seq_start=7, send_period_ms=5, receive_multiplier=1)
    plan: list[tuple[str, Any, str]] = []
    for st, n in ((0, 2), (1, 3), (2, 3), (3, 3), (4, 10)):
        plan += [("", r.message(st), "") for _ in range(n)]
    r.safety = 2
    plan += [("safety_stop_active", r.message(4), "safetyState 2 in COMMANDING_ACTIVE") for _ in range(8)]
    r.safety = 0
    plan += [("", r.message(4), "normal operation again") for _ in range(6)]
    plan += [("", r.message(2), "") for _ in range(3)]
    plan += [("", r.message(0), "") for _ in range(2)]
    run = {"name": "safety-stop-active", "seed": 4004, "send_period_ms": 5, "receive_multiplier": 1,
           "robot_sequence_start": 7, "note": "safetyState 2 (drives TRANSITIONING/OFF) for 8 packets in COMMANDING_ACTIVE"}  # fmt: skip
    return run, plan


SESSIONS = [session_rm2, session_malformed, session_safety_active]


def _bytes_of(item: Any) -> tuple[bytes, dict[str, Any] | None]:
    """The datagram and its decoded content (None: not decodable as a monitoring message)."""
    if isinstance(item, bytes):
        try:
            d = decode("FRIMonitoringMessage", item)
        except (IndexError, ValueError, struct.error, UnicodeDecodeError):
            d = None
        return item, d
    if isinstance(item, tuple) and item[0] == "packed":
        m = item[1]
        packed = frozenset({"JointValues.value", "RobotInfo.driveState"})
        return encode("FRIMonitoringMessage", m, packed), m
    if isinstance(item, tuple) and item[0] == "unknown":
        m = item[1]
        b = bytearray(encode("FRIMonitoringMessage", m))
        b += key(99, 0) + varint(12345) + key(98, 2) + varint(3) + b"abc" + key(97, 1) + struct.pack("<d", 1.5)
        return bytes(b), m
    return encode("FRIMonitoringMessage", item), item


def _set_reflected(item: Any, value: int) -> None:
    m = item[1] if isinstance(item, tuple) else item
    if isinstance(m, dict) and "header" in m and "reflectedSequenceCounter" in m["header"]:
        m["header"]["reflectedSequenceCounter"] = value


#: Cases where the official client's answer comes from state it had left over
#: and this client deliberately rejects the datagram instead.
QUIRKS = {
    "six_joints": "the official client accepts 6 joint values and echoes a 7-vector whose last value is left over "
    "from the previous message; this client rejects a joint array without 7 values",
    "eight_joints": "the official client accepts 8 joint values and echoes the last 7 (shifted); this client rejects "
    "a joint array without 7 values",
}


def write_session(client: Path, out_root: Path, make: Any) -> dict[str, Any]:
    run, plan = make()
    dest = out_root / f"fri-1.15-{run['name']}"
    shutil.rmtree(dest, ignore_errors=True)
    dest.mkdir(parents=True)
    with tempfile.TemporaryDirectory() as tmp:
        tin, tout = Path(tmp) / "in", Path(tmp) / "out"
        # Two passes: the first learns which datagrams the official client
        # answers and with which counter; the second writes that counter
        # into the robot's reflectedSequenceCounter (the last reply received
        # before the message, as a robot does; the official client ignores
        # the field, so the answers of both passes are the same).
        reflected = [0] * len(plan)
        for _ in range(2):
            shutil.rmtree(tin, ignore_errors=True)
            shutil.rmtree(tout, ignore_errors=True)
            tin.mkdir()
            tout.mkdir()
            datagrams = []
            for i, (case, item, note) in enumerate(plan):
                _set_reflected(item, reflected[i])
                b, d = _bytes_of(item)
                (tin / f"robot_{i:04d}.bin").write_bytes(b)
                datagrams.append((case, b, d, note))
            subprocess.run([str(client), str(tin), str(len(plan)), str(tout)], check=True, capture_output=True)
            steps = [json.loads(line) for line in (tout / "steps.jsonl").read_text().splitlines()]
            last = 0
            for i, st in enumerate(steps):
                reflected[i] = last
                if st["replied"]:
                    last = decode("FRICommandMessage", (tout / f"reply_{i:04d}.bin").read_bytes())["header"].get(
                        "sequenceCounter", 0
                    )
        packets = []
        n = 0
        counts: dict[str, dict[str, int]] = {"robot_to_client": {}, "client_to_robot": {}}
        for i, ((case, b, d, note), st) in enumerate(zip(datagrams, steps)):
            state = STATES[d["connectionInfo"]["sessionState"]] if d and "connectionInfo" in d else "IDLE"
            f = f"{n:04d}_robot_to_client.bin"
            (dest / f).write_bytes(b)
            accepted = st["returned"] or st["replied"]
            p: dict[str, Any] = {"n": n, "file": f, "direction": "robot_to_client", "size": len(b),
                                 "session_state": state, "robot_packet": i}  # fmt: skip
            # `decoded` only for what the official client took as a monitoring message
            p["decoded"] = d if (d is not None and accepted) else None
            if d is None:
                p["decode_error"] = "does not decode as FRIMonitoringMessage"
            if case:
                p["case"] = case
                p["case_note"] = note
            if case in QUIRKS:
                p["official_quirk"] = QUIRKS[case]
            cs = {k: v for k, v in st.items() if k != "n"}
            counts["robot_to_client"][state] = counts["robot_to_client"].get(state, 0) + 1
            packets.append(p)
            n += 1
            if st["replied"]:
                rb = (tout / f"reply_{i:04d}.bin").read_bytes()
                rf = f"{n:04d}_client_to_robot.bin"
                (dest / rf).write_bytes(rb)
                cs["reply"] = n
                packets.append({"n": n, "file": rf, "direction": "client_to_robot", "size": len(rb),
                                "session_state": state, "in_reply_to": n - 1,
                                "decoded": decode("FRICommandMessage", rb)})  # fmt: skip
                counts["client_to_robot"][state] = counts["client_to_robot"].get(state, 0) + 1
                n += 1
            p["client_step"] = cs
    index = {
        "fixture_format": 1,
        "protocol": "KUKA Fast Robot Interface (FRI) 1.15, LBR variant (7 joints), protobuf over UDP",
        "recorded_with": "official FRI 1.15 client SDK (C++, ClientApplication + LBRClient; probe_client.cpp of "
        "hardware/tools/fri_reference, datagrams through an in-process IConnection) answering the robot side of "
        "make_recordings.py; every datagram in both directions, in order",
        "run": run,
        "probe": PROBE,
        "counts": counts,
        "packets": packets,
    }
    (dest / "index.json").write_text(json.dumps(index, indent=1) + "\n")
    return {"dir": str(dest), "robot": len(plan), "replies": sum(counts["client_to_robot"].values())}


def check_against(client: Path, fixtures: Path) -> int:
    """Replay a recording's robot datagrams through ``probe_client`` and
    compare every step and reply with what it recorded (the harness check:
    on the shared fixtures, made with the official client over UDP, every
    one of the 244 steps and 218 replies must be identical)."""
    ix = json.loads((fixtures / "index.json").read_text())
    robots = [p for p in ix["packets"] if p["direction"] == "robot_to_client"]
    by_n = {p["n"]: p for p in ix["packets"]}
    bad = 0
    with tempfile.TemporaryDirectory() as tmp:
        tin, tout = Path(tmp) / "in", Path(tmp) / "out"
        tin.mkdir()
        tout.mkdir()
        for i, p in enumerate(robots):
            shutil.copy(fixtures / p["file"], tin / f"robot_{i:04d}.bin")
        subprocess.run([str(client), str(tin), str(len(robots)), str(tout)], check=True, capture_output=True)
        steps = [json.loads(line) for line in (tout / "steps.jsonl").read_text().splitlines()]
        for i, (p, st) in enumerate(zip(robots, steps)):
            cs = p["client_step"]
            for k in ("returned", "replied", "state_change", "probe_k"):
                if cs.get(k) != st.get(k):
                    bad += 1
                    print(f"datagram {p['n']}: {k} {cs.get(k)} recorded, {st.get(k)} now")
            if st["replied"] and cs.get("replied"):
                want = (fixtures / by_n[cs["reply"]]["file"]).read_bytes()
                if (tout / f"reply_{i:04d}.bin").read_bytes() != want:
                    bad += 1
                    print(f"datagram {p['n']}: the reply differs")
    print(f"{len(robots)} steps, {sum(s['replied'] for s in steps)} replies, {bad} differences")
    return 1 if bad else 0


def main(argv: list[str]) -> int:
    if len(argv) == 4 and argv[1] == "--check":
        return check_against(Path(argv[2]), Path(argv[3]))
    if len(argv) != 3:
        print(__doc__, file=sys.stderr)
        return 2
    client, out = Path(argv[1]), Path(argv[2])
    for make in SESSIONS:
        print(write_session(client, out, make))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
