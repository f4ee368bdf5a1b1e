#!/usr/bin/env python3
"""A third-party ROS 2 peer that speaks plain DDS (Eclipse Cyclone DDS), for end-to-end tests.

It is not a ROS 2 node and needs no ROS installation: it talks to a ROS 2 robot the way any
ROS 2 RMW would on the wire.

* ROS topic ``/odom`` is DDS topic ``rt/odom``; ROS type ``nav_msgs/msg/Odometry`` is DDS type
  ``nav_msgs::msg::dds_::Odometry_`` (the naming rmw_cyclonedds and rmw_fastrtps use).
* Samples are XCDR1 ("plain CDR", encapsulation 00 01 = CDR_LE), the representation ROS 2 RMWs
  use by default. Writers here offer only XCDR1; readers accept XCDR1 and XCDR2.
* The Python types are not written by hand: they are generated at run time from the ROS message
  definitions that PyPI ``rosbags`` ships (``rosbags.typesys``), as cyclonedds ``IdlStruct``
  classes: fixed arrays (``float64[36]``) become fixed arrays, ``T[]`` unbounded sequences,
  ``T[<=N]`` bounded sequences, ``string`` unbounded strings, ``string<=N`` bounded strings.

Subcommands: listen, publish, graph, selftest, cdr-check (see --help of each, and README.md).
Needs: ``python3 -m pip install cyclonedds==11.0.1 rosbags==0.11.9`` (deploy/ros/install-peers.sh).
"""

from __future__ import annotations

import argparse
import json
import keyword
import math
import os
import sys
import time

# ---------------------------------------------------------------------------------------------
# Topics and their ROS types.

# The topics `listen` knows by name; any other topic can be given as NAME=pkg/msg/Type.
KNOWN_TOPICS = {
    "odom": "nav_msgs/msg/Odometry",
    "tf": "tf2_msgs/msg/TFMessage",
    "tf_static": "tf2_msgs/msg/TFMessage",
    "imu": "sensor_msgs/msg/Imu",
    "battery_state": "sensor_msgs/msg/BatteryState",
    "joint_states": "sensor_msgs/msg/JointState",
    "diagnostics": "diagnostic_msgs/msg/DiagnosticArray",
    "cmd_vel": "geometry_msgs/msg/Twist",
}
DEFAULT_LISTEN_TOPICS = ["odom", "tf", "imu", "battery_state", "joint_states", "diagnostics"]

# Every type the peer uses; all are generated from rosbags' definitions (nested ones follow).
NEEDED_TYPES = [
    "nav_msgs/msg/Odometry",
    "tf2_msgs/msg/TFMessage",
    "sensor_msgs/msg/Imu",
    "sensor_msgs/msg/BatteryState",
    "sensor_msgs/msg/JointState",
    "diagnostic_msgs/msg/DiagnosticArray",
    "geometry_msgs/msg/Twist",
    "geometry_msgs/msg/TwistStamped",
    "rmw_dds_common/msg/ParticipantEntitiesInfo",
]

DISCOVERY_TOPIC = "ros_discovery_info"  # no rt/ prefix: it is the RMW's own topic
DISCOVERY_TYPE = "rmw_dds_common/msg/ParticipantEntitiesInfo"

DISTROS = {
    # rosbags store name; the rmw_dds_common Gid is 16 bytes from Iron on, 24 bytes before.
    "humble": "ROS2_HUMBLE",
    "iron": "ROS2_IRON",
    "jazzy": "ROS2_JAZZY",
    "kilted": "ROS2_KILTED",
}


def ros_topic_to_dds(name: str) -> str:
    """`odom`, `/odom` -> `rt/odom`; `/robot1/odom` -> `rt/robot1/odom`."""
    return "rt/" + name.strip("/")


def ros_type_to_dds(rostype: str) -> str:
    """`nav_msgs/msg/Odometry` -> `nav_msgs::msg::dds_::Odometry_`."""
    parts = rostype.split("/")
    if len(parts) != 3:
        raise ValueError(f"not a ROS 2 type name (pkg/msg/Type): {rostype}")
    pkg, sub, name = parts
    return f"{pkg}::{sub}::dds_::{name}_"


def dds_type_to_ros(ddstype: str) -> str | None:
    parts = ddstype.split("::")
    if len(parts) == 4 and parts[2] == "dds_" and parts[3].endswith("_"):
        return f"{parts[0]}/{parts[1]}/{parts[3][:-1]}"
    return None


def dds_topic_to_ros(ddstopic: str) -> str | None:
    for prefix in ("rt/", "rq/", "rr/"):
        if ddstopic.startswith(prefix):
            return "/" + ddstopic[len(prefix):]
    return None


# ---------------------------------------------------------------------------------------------
# Networking: must be set up before the first participant is created.

def cyclone_config_for_iface(iface: str) -> str:
    """A CYCLONEDDS_URI that restricts Cyclone to one interface, with multicast on it allowed.

    Cyclone does not use multicast on the loopback interface unless told to (multicast="true"),
    so without this, SPDP discovery inside a namespace that has only `lo` does not happen.
    """
    return (
        '<CycloneDDS xmlns="https://cdds.io/config"><Domain Id="any"><General>'
        f'<Interfaces><NetworkInterface name="{iface}" multicast="true"/></Interfaces>'
        "<AllowMulticast>true</AllowMulticast>"
        "</General></Domain></CycloneDDS>"
    )


def setup_network(args) -> None:
    if getattr(args, "iface", None):
        os.environ["CYCLONEDDS_URI"] = cyclone_config_for_iface(args.iface)


# ---------------------------------------------------------------------------------------------
# JSON helpers.

def json_float(x: float):
    """JSON has no NaN/Infinity: non-finite floats become the strings NaN, Infinity, -Infinity."""
    if math.isnan(x):
        return "NaN"
    if math.isinf(x):
        return "Infinity" if x > 0 else "-Infinity"
    return x


def guid_hex(u) -> str:
    """A uuid.UUID of a DDS GUID (12-byte prefix + 4-byte entity id) as 32 lowercase hex digits."""
    return u.bytes.hex()


# ---------------------------------------------------------------------------------------------
# Types generated from rosbags' message definitions.

class RosTypes:
    """cyclonedds IdlStruct classes made from rosbags.typesys message definitions."""

    def __init__(self, distro: str = "jazzy"):
        from rosbags.typesys import Stores, get_typestore
        from rosbags.interfaces import Nodetype as NT  # the kinds of field: BASE, NAME, ...

        self.distro = distro
        self.NT = NT
        self.store = get_typestore(getattr(Stores, DISTROS[distro]))
        self._classes: dict = {}
        self._fields: dict = {}

    # -- the definitions ---------------------------------------------------------------------
    def fields(self, rostype: str):
        """[(ros field name, python attribute name, (nodetype, arg))] of a message type."""
        if rostype not in self._fields:
            if rostype not in self.store.fielddefs:
                raise KeyError(f"rosbags ({self.distro}) has no message definition for {rostype}")
            _consts, fdefs = self.store.fielddefs[rostype]
            out = []
            for fname, desc in fdefs:
                attr = fname + "_" if keyword.iskeyword(fname) else fname
                out.append((fname, attr, desc))
            if not out:  # an empty .msg: rosidl gives the struct one dummy member
                out.append(("structure_needs_at_least_one_member",
                            "structure_needs_at_least_one_member",
                            (self.NT.BASE, ("uint8", 0))))
            self._fields[rostype] = out
        return self._fields[rostype]

    # -- the IDL types -----------------------------------------------------------------------
    def _base_idl(self, tname: str, bound: int):
        from cyclonedds.idl import types as t
        table = {
            "bool": bool,
            "byte": t.byte,      # msg byte  -> IDL octet
            "char": t.uint8,     # msg char  -> IDL uint8 (rosidl's mapping)
            "int8": t.int8, "uint8": t.uint8,
            "int16": t.int16, "uint16": t.uint16,
            "int32": t.int32, "uint32": t.uint32,
            "int64": t.int64, "uint64": t.uint64,
            "float32": t.float32, "float64": t.float64,
        }
        if tname in table:
            return table[tname]
        if tname == "string":
            return t.bounded_str[bound] if bound else str
        raise NotImplementedError(f"field type {tname} is not supported (wstring?)")

    def _idl(self, desc):
        from cyclonedds.idl import types as t
        NT = self.NT
        kind, arg = desc
        if kind == NT.BASE:
            return self._base_idl(*arg)
        if kind == NT.NAME:
            return self.cls(arg)
        if kind == NT.ARRAY:
            sub, n = arg
            return t.array[self._idl(sub), n]
        if kind == NT.SEQUENCE:
            sub, n = arg
            return t.sequence[self._idl(sub), n] if n else t.sequence[self._idl(sub)]
        raise NotImplementedError(f"field kind {kind}")

    def cls(self, rostype: str):
        """The IdlStruct class of a ROS type, with its DDS type name."""
        if rostype not in self._classes:
            from cyclonedds.idl import make_idl_struct
            fields, annotations = {}, {}
            for fname, attr, desc in self.fields(rostype):
                fields[attr] = self._idl(desc)
                if attr != fname:
                    annotations[attr] = {"name": fname}
            self._classes[rostype] = make_idl_struct(
                rostype.replace("/", "_"), ros_type_to_dds(rostype), fields,
                field_annotations=annotations or None)
        return self._classes[rostype]

    # -- values --------------------------------------------------------------------------------
    def _default(self, desc):
        NT = self.NT
        kind, arg = desc
        if kind == NT.BASE:
            tname = arg[0]
            if tname == "bool":
                return False
            if tname == "string":
                return ""
            if tname.startswith("float"):
                return 0.0
            return 0
        if kind == NT.NAME:
            return self.make(arg)
        if kind == NT.ARRAY:
            sub, n = arg
            return [self._default(sub) for _ in range(n)]
        return []

    def _from_plain(self, desc, value):
        NT = self.NT
        kind, arg = desc
        if kind == NT.BASE:
            tname = arg[0]
            if tname.startswith("float"):
                return float(value)
            if tname == "bool":
                return bool(value)
            if tname == "string":
                return str(value)
            return int(value)
        if kind == NT.NAME:
            return self.make(arg, value)
        sub, n = arg
        items = [self._from_plain(sub, v) for v in value]
        if kind == NT.ARRAY and len(items) != n:
            raise ValueError(f"fixed array needs {n} elements, got {len(items)}")
        return items

    def make(self, rostype: str, plain: dict | None = None):
        """An instance of the ROS type from nested dicts (missing fields are zero/empty)."""
        plain = plain or {}
        unknown = set(plain) - {f for f, _, _ in self.fields(rostype)}
        if unknown:
            raise KeyError(f"{rostype} has no field(s) {sorted(unknown)}")
        kwargs = {}
        for fname, attr, desc in self.fields(rostype):
            kwargs[attr] = (self._from_plain(desc, plain[fname]) if fname in plain
                            else self._default(desc))
        return self.cls(rostype)(**kwargs)

    def _to_plain(self, desc, value):
        NT = self.NT
        kind, arg = desc
        if kind == NT.BASE:
            if isinstance(value, float):
                return json_float(value)
            return value
        if kind == NT.NAME:
            return self.to_plain(arg, value)
        sub, _n = arg
        return [self._to_plain(sub, v) for v in value]

    def to_plain(self, rostype: str, obj) -> dict:
        """A sample as nested dicts with the ROS field names (JSON-safe)."""
        return {fname: self._to_plain(desc, getattr(obj, attr))
                for fname, attr, desc in self.fields(rostype)}

    # -- rosbags' own CDR, an independent implementation to compare bytes with ------------------
    def to_rosbags(self, rostype: str, plain: dict):
        import numpy as np
        NT = self.NT
        dtypes = {"bool": np.bool_, "byte": np.uint8, "char": np.uint8, "int8": np.int8,
                  "uint8": np.uint8, "int16": np.int16, "uint16": np.uint16, "int32": np.int32,
                  "uint32": np.uint32, "int64": np.int64, "uint64": np.uint64,
                  "float32": np.float32, "float64": np.float64}

        def conv(desc, value):
            kind, arg = desc
            if kind == NT.BASE:
                return value
            if kind == NT.NAME:
                return self.to_rosbags(arg, value)
            sub, _n = arg
            if sub[0] == NT.BASE and sub[1][0] in dtypes:
                return np.array(value, dtype=dtypes[sub[1][0]])
            return [conv(sub, v) for v in value]

        full = self.to_plain(rostype, self.make(rostype, plain))
        kwargs = {fname: conv(desc, full[fname]) for fname, _attr, desc in self.fields(rostype)}
        return self.store.types[rostype](**kwargs)


# ---------------------------------------------------------------------------------------------
# DDS plumbing.

def xcdr1_writer_policy():
    from cyclonedds.qos import Policy
    return Policy.DataRepresentation(use_cdrv0_representation=True)


def any_repr_reader_policy():
    from cyclonedds.qos import Policy
    return Policy.DataRepresentation(use_cdrv0_representation=True, use_xcdrv2_representation=True)


def reader_qos(topic_name: str):
    """Best-effort, volatile, keep-last 100: matches reliable and best-effort writers alike.

    tf_static is latched in ROS 2 (reliable + transient-local): its reader is reliable and
    transient-local, or it would not get the samples written before it joined.
    """
    from cyclonedds.qos import Policy, Qos
    from cyclonedds.util import duration
    if topic_name.strip("/").split("/")[-1] == "tf_static":
        return Qos(Policy.Reliability.Reliable(max_blocking_time=duration(milliseconds=100)),
                   Policy.Durability.TransientLocal, Policy.History.KeepLast(100),
                   any_repr_reader_policy())
    return Qos(Policy.Reliability.BestEffort, Policy.Durability.Volatile,
               Policy.History.KeepLast(100), any_repr_reader_policy())


def writer_qos(transient_local: bool = False, depth: int = 10):
    """ROS 2's default publisher profile (reliable, volatile, keep-last 10), XCDR1 only."""
    from cyclonedds.qos import Policy, Qos
    from cyclonedds.util import duration
    return Qos(Policy.Reliability.Reliable(max_blocking_time=duration(milliseconds=100)),
               Policy.Durability.TransientLocal if transient_local else Policy.Durability.Volatile,
               Policy.History.KeepLast(depth), xcdr1_writer_policy())


def discovery_qos(writer: bool):
    """ros_discovery_info: reliable, transient-local (readers keep many: it is keyless)."""
    from cyclonedds.qos import Policy, Qos
    from cyclonedds.util import duration
    return Qos(Policy.Reliability.Reliable(max_blocking_time=duration(milliseconds=100)),
               Policy.Durability.TransientLocal,
               Policy.History.KeepLast(1 if writer else 1000),
               xcdr1_writer_policy() if writer else any_repr_reader_policy())


def take_raw(reader, n: int = 256):
    """[(serialized bytes incl. the 4-byte encapsulation header, SampleInfo)] taken from reader."""
    from cyclonedds._clayer import ddspy_take
    from cyclonedds.core import DDSException, InstanceState, SampleState, ViewState
    ret = ddspy_take(reader._ref, SampleState.Any | ViewState.Any | InstanceState.Any, n)
    if isinstance(ret, int):
        raise DDSException(ret, "ddspy_take")
    return ret


def encapsulation_name(hdr: bytes) -> str:
    return {
        b"\x00\x00": "CDR_BE", b"\x00\x01": "CDR_LE",            # XCDR1 plain
        b"\x00\x02": "PL_CDR_BE", b"\x00\x03": "PL_CDR_LE",      # XCDR1 parameter list
        b"\x00\x06": "CDR2_BE", b"\x00\x07": "CDR2_LE",          # XCDR2 plain
        b"\x00\x08": "D_CDR2_BE", b"\x00\x09": "D_CDR2_LE",      # XCDR2 delimited
        b"\x00\x0a": "PL_CDR2_BE", b"\x00\x0b": "PL_CDR2_LE",
    }.get(bytes(hdr[:2]), "unknown")


def qos_summary(qos) -> dict:
    """The QoS of a discovered endpoint, as plain words."""
    from cyclonedds.qos import Policy
    out = {}

    def get(policy):
        try:
            return qos[policy]
        except Exception:
            return None

    rel = get(Policy.Reliability)
    if rel is not None:
        out["reliability"] = "best_effort" if rel == Policy.Reliability.BestEffort else "reliable"
    dur = get(Policy.Durability)
    if dur is not None:
        out["durability"] = {
            Policy.Durability.Volatile: "volatile",
            Policy.Durability.TransientLocal: "transient_local",
            Policy.Durability.Transient: "transient",
            Policy.Durability.Persistent: "persistent",
        }.get(dur, str(dur))
    hist = get(Policy.History)
    if hist is not None:
        out["history"] = "keep_all" if hist == Policy.History.KeepAll else f"keep_last:{hist.depth}"
    rep = get(Policy.DataRepresentation)
    if rep is not None:
        reps = []
        if rep.use_cdrv0_representation:
            reps.append("XCDR1")
        if rep.use_xcdrv2_representation:
            reps.append("XCDR2")
        out["data_representation"] = reps
    ud = get(Policy.Userdata)
    if ud is not None:
        out["user_data"] = ud.data.decode("utf-8", "replace")
    return out


class Discovery:
    """Reads the builtin topics DCPSParticipant, DCPSPublication and DCPSSubscription."""

    def __init__(self, dp):
        from cyclonedds.builtin import (BuiltinDataReader, BuiltinTopicDcpsParticipant,
                                        BuiltinTopicDcpsPublication,
                                        BuiltinTopicDcpsSubscription)
        self.dp = dp
        self.self_key = guid_hex(dp.get_guid())
        self.readers = {
            "participants": BuiltinDataReader(dp, BuiltinTopicDcpsParticipant),
            "publications": BuiltinDataReader(dp, BuiltinTopicDcpsPublication),
            "subscriptions": BuiltinDataReader(dp, BuiltinTopicDcpsSubscription),
        }
        self.seen = {k: {} for k in self.readers}

    def poll(self) -> None:
        from cyclonedds.core import InstanceState
        now_mono, now_real = time.monotonic_ns(), time.time_ns()
        for kind, reader in self.readers.items():
            while True:
                samples = reader.take(N=256)
                if not samples:
                    break
                for s in samples:
                    info = s.sample_info
                    key = guid_hex(s.key)
                    alive = info.instance_state == InstanceState.Alive
                    entry = self.seen[kind].get(key)
                    if entry is None:
                        if not info.valid_data:
                            continue
                        entry = {"key": key, "guid_prefix": key[:24],
                                 "first_seen_monotonic_ns": now_mono,
                                 "first_seen_realtime_ns": now_real}
                        self.seen[kind][key] = entry
                    entry["alive"] = alive
                    if not info.valid_data:
                        continue
                    if kind == "participants":
                        entry["local"] = key == self.self_key
                        entry.update(qos_summary(s.qos))
                    else:
                        pkey = guid_hex(s.participant_key)
                        entry.update({
                            "participant_key": pkey,
                            "local": pkey == self.self_key,
                            "topic_name": s.topic_name,
                            "type_name": s.type_name,
                            "ros_topic": dds_topic_to_ros(s.topic_name),
                            "ros_type": dds_type_to_ros(s.type_name),
                            "has_type_info": s.type_id is not None,
                            "qos": qos_summary(s.qos),
                        })

    def result(self) -> dict:
        return {k: sorted(v.values(), key=lambda e: (e.get("topic_name", ""), e["key"]))
                for k, v in self.seen.items()}


def make_participant(args):
    from cyclonedds.domain import DomainParticipant
    return DomainParticipant(args.domain)


def parse_topic_specs(spec: str):
    """'odom,imu,cmd_vel=geometry_msgs/msg/TwistStamped' -> [(ros topic name, ros type)]."""
    out = []
    for item in [s.strip() for s in spec.split(",") if s.strip()]:
        if "=" in item:
            name, rostype = item.split("=", 1)
        else:
            name = item
            base = item.strip("/").split("/")[-1]
            if base not in KNOWN_TOPICS:
                raise SystemExit(f"dds_peer: unknown topic {item!r}: give its type as "
                                 f"{item}=pkg/msg/Type (known: {', '.join(KNOWN_TOPICS)})")
            rostype = KNOWN_TOPICS[base]
        out.append((name.strip("/"), rostype))
    return out


# ---------------------------------------------------------------------------------------------
# listen

class TopicListener:
    def __init__(self, types: RosTypes, dp, ros_name: str, rostype: str):
        from cyclonedds.sub import DataReader
        from cyclonedds.topic import Topic
        self.types, self.ros_name, self.rostype = types, ros_name, rostype
        self.dds_topic = ros_topic_to_dds(ros_name)
        self.cls = types.cls(rostype)
        self.topic = Topic(dp, self.dds_topic, self.cls)
        self.reader = DataReader(dp, self.topic, qos=reader_qos(ros_name))
        self.messages: list = []
        self.decode_errors = 0

    def drain(self) -> int:
        n = 0
        while True:
            batch = take_raw(self.reader)
            if not batch:
                return n
            mono, real = time.monotonic_ns(), time.time_ns()
            for data, info in batch:
                if not info.valid_data:
                    continue
                entry = {
                    "recv_monotonic_ns": mono,
                    "recv_realtime_ns": real,
                    "source_timestamp_ns": info.source_timestamp,
                    "encapsulation": bytes(data[:2]).hex(),
                    "encapsulation_name": encapsulation_name(data[:2]),
                    "size": len(data),
                }
                try:
                    entry["data"] = self.types.to_plain(self.rostype, self.cls.deserialize(data))
                except Exception as e:  # a mismatched type: record it, keep going
                    self.decode_errors += 1
                    entry["decode_error"] = f"{type(e).__name__}: {e}"
                    entry["raw_hex"] = bytes(data[:256]).hex()
                self.messages.append(entry)
                n += 1

    def summary(self, with_messages: bool = True) -> dict:
        out = {
            "ros_topic": "/" + self.ros_name,
            "dds_topic": self.dds_topic,
            "ros_type": self.rostype,
            "dds_type": ros_type_to_dds(self.rostype),
            "count": len(self.messages),
            "decode_errors": self.decode_errors,
            "matched_publications": len(self.reader.get_matched_publications()),
        }
        if with_messages:
            out["messages"] = self.messages
        return out


def run_listen(types: RosTypes, dp, specs, seconds: float, on_tick=None):
    from cyclonedds.core import InstanceState, ReadCondition, SampleState, ViewState, WaitSet
    from cyclonedds.util import duration
    disc = Discovery(dp)
    listeners = [TopicListener(types, dp, name, rostype) for name, rostype in specs]
    ws = WaitSet(dp)
    conds = []
    for lst in listeners:
        c = ReadCondition(lst.reader, SampleState.Any | ViewState.Any | InstanceState.Any)
        ws.attach(c)
        conds.append(c)
    start_mono, start_real = time.monotonic_ns(), time.time_ns()
    deadline = time.monotonic() + seconds
    last_disc = 0.0
    while True:
        now = time.monotonic()
        if now >= deadline:
            break
        if on_tick is not None:
            on_tick()
        ws.wait(duration(seconds=min(0.05, deadline - now)))
        for lst in listeners:
            lst.drain()
        if now - last_disc > 0.1:
            disc.poll()
            last_disc = now
    for lst in listeners:
        lst.drain()
    disc.poll()
    result = {
        "tool": "dds_peer listen",
        "seconds": seconds,
        "started_monotonic_ns": start_mono,
        "started_realtime_ns": start_real,
        "ended_monotonic_ns": time.monotonic_ns(),
        "ended_realtime_ns": time.time_ns(),
        "self_participant": disc.self_key,
        "topics": {lst.ros_name: lst.summary() for lst in listeners},
        "counts": {lst.ros_name: len(lst.messages) for lst in listeners},
    }
    result.update(disc.result())
    for c in conds:
        ws.detach(c)
    return result


def cmd_listen(args) -> int:
    types = RosTypes(args.distro)
    specs = parse_topic_specs(args.topics)
    dp = make_participant(args)
    result = run_listen(types, dp, specs, args.seconds)
    result["domain"] = args.domain
    write_json(result, args.out)
    counts = ", ".join(f"{k}={v}" for k, v in result["counts"].items())
    remote = [p for p in result["participants"] if not p.get("local")]
    print(f"dds_peer listen: {counts}; {len(remote)} other participant(s); wrote {args.out}")
    return 0


def write_json(obj, path: str | None) -> None:
    text = json.dumps(obj, indent=1, allow_nan=False)
    if path in (None, "-"):
        print(text)
    else:
        tmp = path + ".tmp"
        with open(tmp, "w") as f:
            f.write(text + "\n")
        os.replace(tmp, path)


# ---------------------------------------------------------------------------------------------
# publish

def twist_plain(v: float, w: float, nan: bool) -> dict:
    return {"linear": {"x": float("nan") if nan else v, "y": 0.0, "z": 0.0},
            "angular": {"x": 0.0, "y": 0.0, "z": w}}


def stamp_plain(ns: int) -> dict:
    return {"sec": ns // 1_000_000_000, "nanosec": ns % 1_000_000_000}


def wait_matched(writer, timeout_s: float) -> int:
    deadline = time.monotonic() + timeout_s
    while True:
        n = writer.get_publication_matched_status().current_count
        if n > 0 or time.monotonic() >= deadline:
            return n
        time.sleep(0.01)


def cmd_publish(args) -> int:
    from cyclonedds.pub import DataWriter
    from cyclonedds.topic import Topic
    from cyclonedds.util import duration
    types = RosTypes(args.distro)
    rostype = "geometry_msgs/msg/TwistStamped" if args.stamped else "geometry_msgs/msg/Twist"
    dp = make_participant(args)
    dds_topic = ros_topic_to_dds(args.topic)
    if args.malformed:
        # The type name of the real one, a layout of one byte: what a peer built against another
        # definition sends. The receiver's CDR decoder must refuse it.
        from cyclonedds.idl import make_idl_struct
        from cyclonedds.idl import types as idl_types
        cls = make_idl_struct("Malformed", ros_type_to_dds(rostype), {"b": idl_types.uint8})
        topic = Topic(dp, dds_topic, cls)
    else:
        topic = Topic(dp, dds_topic, types.cls(rostype))
    writer = DataWriter(dp, topic, qos=writer_qos())
    matched_at_start = None
    if args.wait_match > 0:
        matched_at_start = wait_matched(writer, args.wait_match)
        if matched_at_start:
            # The writer has seen the reader; give the reader a moment to see the writer too
            # (a best-effort reader drops samples from a writer it has not matched yet).
            time.sleep(0.2)
    period = 1.0 / args.rate
    start = time.monotonic()
    end = start + args.seconds
    sent, max_matched = 0, 0
    offset_ns = int(round(args.stamp_offset_s * 1e9))
    first_real = last_real = None
    sends = []
    while True:
        due = start + sent * period
        now = time.monotonic()
        if due >= end:
            break
        if due > now:
            time.sleep(due - now)
        v = args.v + sent * args.v_step
        twist = twist_plain(v, args.w, args.nan)
        real = time.time_ns()
        if args.malformed:
            msg = cls(b=7)
        elif args.stamped:
            msg = types.make(rostype, {"header": {"stamp": stamp_plain(real + offset_ns),
                                                  "frame_id": args.frame},
                                       "twist": twist})
        else:
            msg = types.make(rostype, twist)
        writer.write(msg)
        if args.v_step:
            sends.append([real, v])
        first_real = first_real or real
        last_real = real
        sent += 1
        max_matched = max(max_matched, writer.get_publication_matched_status().current_count)
    writer.wait_for_acks(duration(seconds=1))
    report = {"sent": sent, "topic": dds_topic, "type": ros_type_to_dds(rostype),
              "rate_hz": args.rate, "seconds": args.seconds,
              "v": args.v, "w": args.w, "nan": args.nan,
              "stamped": args.stamped, "stamp_offset_s": args.stamp_offset_s,
              "frame": args.frame if args.stamped else None,
              "first_send_realtime_ns": first_real, "last_send_realtime_ns": last_real,
              "matched_subscribers_at_start": matched_at_start,
              "matched_subscribers_max": max_matched,
              "malformed": args.malformed}
    if args.v_step:
        report["sends"] = sends
    print(json.dumps(report, allow_nan=False))
    return 0


# ---------------------------------------------------------------------------------------------
# graph

def gid_hex(gid) -> str:
    return bytes(gid.data).hex()


class DiscoveryInfoDecoder:
    """Decodes ros_discovery_info samples of any distro: the Gid is 16 bytes (Iron and later) or
    24 bytes (Humble and earlier); the sample's own length tells which."""

    def __init__(self, primary: RosTypes):
        self.candidates = [primary]
        other = "humble" if len(primary.make("rmw_dds_common/msg/Gid").data) == 16 else "jazzy"
        self.candidates.append(RosTypes(other))

    def decode(self, data: bytes):
        from cyclonedds.idl._support import Buffer
        errors = []
        for types in self.candidates:
            cls = types.cls(DISCOVERY_TYPE)
            try:
                buf = Buffer(data, align_offset=4)
                obj = cls.__idl__.deserialize(buf, has_header=True)
                used = buf.tell()
            except Exception as e:
                errors.append(f"{types.distro}: {type(e).__name__}: {e}")
                continue
            if len(data) - used < 4 and self._sane(obj):
                return types, obj
            errors.append(f"{types.distro}: {len(data) - used} bytes left over")
        raise ValueError("; ".join(errors))

    @staticmethod
    def _sane(obj) -> bool:
        for n in obj.node_entities_info_seq:
            if not n.node_namespace.startswith("/") or not n.node_name:
                return False
        return True


def node_fqn(namespace: str, name: str) -> str:
    return (namespace.rstrip("/") + "/" + name) if namespace != "/" else "/" + name


def run_graph(types: RosTypes, dp, seconds: float, on_tick=None) -> dict:
    from cyclonedds.sub import DataReader
    from cyclonedds.topic import Topic
    disc = Discovery(dp)
    decoder = DiscoveryInfoDecoder(types)
    # One reader per Gid size: where both sides send XTypes type information, a writer of the
    # 24-byte Gid (Humble) matches only a reader of that type, and a 16-byte one (Jazzy) likewise.
    readers = []
    for t in decoder.candidates:
        topic = Topic(dp, DISCOVERY_TOPIC, t.cls(DISCOVERY_TYPE))
        readers.append(DataReader(dp, topic, qos=discovery_qos(writer=False)))
    latest = {}        # participant gid (hex) -> last decoded ParticipantEntitiesInfo
    errors = []
    deadline = time.monotonic() + seconds
    while True:
        if on_tick is not None:
            on_tick()
        for reader, data, info in [(r, d, i) for r in readers for d, i in take_raw(r)]:
            if not info.valid_data:
                continue
            publisher = reader.get_matched_publication_data(info.publication_handle)
            try:
                dtypes, obj = decoder.decode(data)
            except ValueError as e:
                errors.append(str(e))
                continue
            plain = dtypes.to_plain(DISCOVERY_TYPE, obj)
            g = bytes(plain["gid"]["data"]).hex()
            latest[g] = {
                "gid": g,
                "gid_size": len(plain["gid"]["data"]),
                "distro_decoded_as": dtypes.distro,
                "writer_participant_key": guid_hex(publisher.participant_key) if publisher else None,
                "recv_realtime_ns": time.time_ns(),
                "source_timestamp_ns": info.source_timestamp,
                "encapsulation": bytes(data[:2]).hex(),
                "nodes": [{
                    "namespace": n["node_namespace"],
                    "name": n["node_name"],
                    "fqn": node_fqn(n["node_namespace"], n["node_name"]),
                    "reader_gids": [bytes(x["data"]).hex() for x in n["reader_gid_seq"]],
                    "writer_gids": [bytes(x["data"]).hex() for x in n["writer_gid_seq"]],
                } for n in plain["node_entities_info_seq"]],
            }
        disc.poll()
        if time.monotonic() >= deadline:
            break
        time.sleep(0.05)
    d = disc.result()
    pubs = {e["key"]: e for e in d["publications"]}
    subs = {e["key"]: e for e in d["subscriptions"]}

    def endpoint(e):
        return {"topic_name": e.get("topic_name"), "type_name": e.get("type_name"),
                "ros_topic": e.get("ros_topic"), "ros_type": e.get("ros_type"),
                "key": e["key"], "qos": e.get("qos")}

    participants = []
    nodes = []
    for p in d["participants"]:
        entry = dict(p)
        entry["ros_discovery_info"] = None
        entry["nodes"] = []
        for g, info in latest.items():
            if g[:32] == p["key"] or info["writer_participant_key"] == p["key"]:
                entry["ros_discovery_info"] = info
                for n in info["nodes"]:
                    node = {
                        "namespace": n["namespace"], "name": n["name"], "fqn": n["fqn"],
                        "publishers": [endpoint(pubs[w[:32]]) for w in n["writer_gids"]
                                       if w[:32] in pubs],
                        "subscribers": [endpoint(subs[r[:32]]) for r in n["reader_gids"]
                                        if r[:32] in subs],
                        "writer_gids": n["writer_gids"], "reader_gids": n["reader_gids"],
                    }
                    entry["nodes"].append(node)
                    nodes.append(n["fqn"])
        entry["publications"] = [endpoint(e) for e in d["publications"]
                                 if e.get("participant_key") == p["key"]]
        entry["subscriptions"] = [endpoint(e) for e in d["subscriptions"]
                                  if e.get("participant_key") == p["key"]]
        participants.append(entry)
    # ros_discovery_info from a participant whose DCPSParticipant was not (yet) seen
    known = {p["key"] for p in d["participants"]}
    orphans = [i for g, i in latest.items()
               if g[:32] not in known and i["writer_participant_key"] not in known]
    for info in orphans:
        nodes.extend(n["fqn"] for n in info["nodes"])
    return {
        "tool": "dds_peer graph",
        "seconds": seconds,
        "self_participant": disc.self_key,
        "nodes": sorted(nodes),                 # what `ros2 node list` would print
        "participants": participants,
        "orphan_ros_discovery_info": orphans,
        "decode_errors": errors,
    }


def cmd_graph(args) -> int:
    types = RosTypes(args.distro)
    dp = make_participant(args)
    result = run_graph(types, dp, args.seconds)
    result["domain"] = args.domain
    write_json(result, args.out)
    return 0


# ---------------------------------------------------------------------------------------------
# A stand-in robot for the self-checks: odom with known fixed arrays, and a ROS node announced
# on ros_discovery_info.

def known_odometry(types: RosTypes, seq: int = 0) -> dict:
    return {
        "header": {"stamp": {"sec": 1700000000 + seq, "nanosec": 123456789},
                   "frame_id": "odom"},
        "child_frame_id": "base_link",
        "pose": {"pose": {"position": {"x": 1.5, "y": -2.25, "z": 0.0},
                          "orientation": {"x": 0.0, "y": 0.0, "z": 0.5, "w": 0.8660254037844386}},
                 "covariance": [float(i) for i in range(36)]},
        "twist": {"twist": {"linear": {"x": 0.25 + seq, "y": 0.0, "z": 0.0},
                            "angular": {"x": 0.0, "y": 0.0, "z": -0.5}},
                  "covariance": [float(100 + i) for i in range(36)]},
    }


def known_imu() -> dict:
    return {"header": {"stamp": {"sec": 5, "nanosec": 6}, "frame_id": "imu_link"},
            "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0},
            "orientation_covariance": [0.01 * i for i in range(9)],
            "angular_velocity": {"x": 0.1, "y": 0.2, "z": 0.3},
            "angular_velocity_covariance": [-1.0] + [0.0] * 8,
            "linear_acceleration": {"x": 0.0, "y": 0.0, "z": 9.81},
            "linear_acceleration_covariance": [0.5] * 9}


class MockRobot:
    """Writers a ROS 2 robot would have, plus its ros_discovery_info (one node)."""

    def __init__(self, types: RosTypes, dp, node_name: str, namespace: str = "/"):
        from cyclonedds.pub import DataWriter
        from cyclonedds.topic import Topic
        self.types, self.dp = types, dp
        self.writers = {}
        for name, rostype in [("odom", "nav_msgs/msg/Odometry"), ("imu", "sensor_msgs/msg/Imu"),
                              ("cmd_vel_echo", "geometry_msgs/msg/Twist")]:
            t = Topic(dp, ros_topic_to_dds(name), types.cls(rostype))
            self.writers[name] = (rostype, DataWriter(dp, t, qos=writer_qos()))
        t = Topic(dp, DISCOVERY_TOPIC, types.cls(DISCOVERY_TYPE))
        self.disc_writer = DataWriter(dp, t, qos=discovery_qos(writer=True))
        gid_len = len(types.make("rmw_dds_common/msg/Gid").data)

        def gid(entity):
            b = entity.get_guid().bytes
            return {"data": list(b + bytes(gid_len - len(b)))}

        self.disc_writer.write(types.make(DISCOVERY_TYPE, {
            "gid": gid(dp),
            "node_entities_info_seq": [{
                "node_namespace": namespace, "node_name": node_name,
                "reader_gid_seq": [],
                "writer_gid_seq": [gid(w) for _, w in self.writers.values()],
            }],
        }))
        self.seq = 0

    def write(self, name: str, plain: dict) -> None:
        rostype, w = self.writers[name]
        w.write(self.types.make(rostype, plain))

    def tick(self) -> None:
        self.write("odom", known_odometry(self.types, self.seq))
        self.write("imu", known_imu())
        self.write("cmd_vel_echo", twist_plain(0.3, -0.2, False))
        self.seq += 1


def cmd_mock_robot(args) -> int:
    types = RosTypes(args.distro)
    dp = make_participant(args)
    robot = MockRobot(types, dp, args.node_name, args.namespace)
    end = time.monotonic() + args.seconds
    while time.monotonic() < end:
        robot.tick()
        time.sleep(1.0 / args.rate)
    print(json.dumps({"mock_robot": args.node_name, "sent_per_topic": robot.seq,
                      "participant": guid_hex(dp.get_guid())}))
    return 0


# ---------------------------------------------------------------------------------------------
# cdr-check: bytes of a known Odometry, compared with rosbags' independent CDR serializer.

def cdr_check(types: RosTypes) -> dict:
    plain = known_odometry(types)
    rostype = "nav_msgs/msg/Odometry"
    ours = types.make(rostype, plain).serialize(use_version_2=False)
    # cyclonedds' writer pads a sample to a multiple of 4 before handing it to the C library;
    # rosbags does not; compare the unpadded bytes.
    theirs = types.store.serialize_cdr(types.to_rosbags(rostype, plain), rostype)
    back = types.to_plain(rostype, types.cls(rostype).deserialize(ours))
    # where the covariance array lies: header(4) + stamp(8) + "odom"(4+5) + pad ... computed here
    # by searching for the little-endian doubles 0.0, 1.0, 2.0.
    import struct
    cov = struct.pack("<3d", 0.0, 1.0, 2.0)
    return {
        "type": ros_type_to_dds(rostype),
        "length": len(ours),
        "first_bytes": ours[:32].hex(" "),
        "encapsulation": ours[:2].hex(),
        "encapsulation_name": encapsulation_name(ours[:2]),
        "options": ours[2:4].hex(),
        "rosbags_length": len(theirs),
        "equal_to_rosbags_cdr": ours == bytes(theirs),
        "roundtrip_equal": back == types.to_plain(rostype, types.make(rostype, plain)),
        "pose_covariance_offset": ours.find(cov),
    }


def cmd_cdr_check(args) -> int:
    r = cdr_check(RosTypes(args.distro))
    print(json.dumps(r, indent=1))
    ok = r["encapsulation"] == "0001" and r["equal_to_rosbags_cdr"] and r["roundtrip_equal"]
    print("cdr-check: " + ("OK" if ok else "FAILED"))
    return 0 if ok else 1


# ---------------------------------------------------------------------------------------------
# selftest: publish an Odometry, an Imu, a Twist and a TwistStamped and a ros_discovery_info, and
# read them back through DDS in the same process (two participants).

def cmd_selftest(args) -> int:
    from cyclonedds.pub import DataWriter
    from cyclonedds.topic import Topic
    types = RosTypes(args.distro)
    checks = []

    def check(name, ok, detail=""):
        checks.append({"check": name, "ok": bool(ok), "detail": detail})
        print(f"  {'ok  ' if ok else 'FAIL'} {name}{(': ' + detail) if detail else ''}")

    print("selftest: CDR bytes")
    r = cdr_check(types)
    check("Odometry encapsulation is 00 01 (CDR_LE, XCDR1)", r["encapsulation"] == "0001",
          r["first_bytes"])
    check("Odometry bytes equal rosbags' CDR", r["equal_to_rosbags_cdr"],
          f"{r['length']} bytes")

    print("selftest: round trip through DDS")
    dp_pub = make_participant(args)
    dp_sub = make_participant(args)
    robot = MockRobot(types, dp_pub, "balanced")
    tw_topic = Topic(dp_pub, ros_topic_to_dds("cmd_vel"), types.cls("geometry_msgs/msg/Twist"))
    tw_writer = DataWriter(dp_pub, tw_topic, qos=writer_qos())
    ts_topic = Topic(dp_pub, ros_topic_to_dds("cmd_vel_stamped"),
                     types.cls("geometry_msgs/msg/TwistStamped"))
    ts_writer = DataWriter(dp_pub, ts_topic, qos=writer_qos())
    stamp_ns = time.time_ns()

    next_tick = [0.0]

    def tick():  # 50 Hz
        now = time.monotonic()
        if now < next_tick[0]:
            return
        next_tick[0] = now + 0.02
        robot.tick()
        tw_writer.write(types.make("geometry_msgs/msg/Twist", twist_plain(0.4, 0.1, True)))
        ts_writer.write(types.make("geometry_msgs/msg/TwistStamped", {
            "header": {"stamp": stamp_plain(stamp_ns), "frame_id": "base_link"},
            "twist": twist_plain(0.4, 0.1, False)}))

    specs = [("odom", KNOWN_TOPICS["odom"]), ("imu", KNOWN_TOPICS["imu"]),
             ("cmd_vel", KNOWN_TOPICS["cmd_vel"]),
             ("cmd_vel_stamped", "geometry_msgs/msg/TwistStamped")]
    res = run_listen(types, dp_sub, specs, args.seconds, on_tick=tick)
    topics = res["topics"]
    for name in ("odom", "imu", "cmd_vel", "cmd_vel_stamped"):
        check(f"received {name}", topics[name]["count"] > 0, f"{topics[name]['count']} samples")
    if topics["odom"]["count"]:
        m = topics["odom"]["messages"][0]
        want = types.to_plain("nav_msgs/msg/Odometry",
                              types.make("nav_msgs/msg/Odometry", known_odometry(types, 0)))
        check("odom encapsulation 0001 (XCDR1)", m["encapsulation"] == "0001", m["encapsulation"])
        check("odom first sample equals what was sent (float64[36] covariances)",
              m["data"] == want)
        check("odom pose covariance is 36 values 0..35",
              m["data"]["pose"]["covariance"] == [float(i) for i in range(36)])
    if topics["imu"]["count"]:
        d = topics["imu"]["messages"][0]["data"]
        check("imu covariances are float64[9]",
              all(len(d[k]) == 9 for k in ("orientation_covariance",
                                           "angular_velocity_covariance",
                                           "linear_acceleration_covariance")))
    if topics["cmd_vel"]["count"]:
        d = topics["cmd_vel"]["messages"][0]["data"]
        check("cmd_vel NaN linear.x arrives as NaN", d["linear"]["x"] == "NaN", str(d["linear"]))
    if topics["cmd_vel_stamped"]["count"]:
        d = topics["cmd_vel_stamped"]["messages"][0]["data"]
        check("cmd_vel_stamped stamp and frame", d["header"]["stamp"] == stamp_plain(stamp_ns)
              and d["header"]["frame_id"] == "base_link", json.dumps(d["header"]))
    pubs = {(p["topic_name"], p["type_name"]) for p in res["publications"] if not p["local"]}
    check("DCPSPublication shows rt/odom as nav_msgs::msg::dds_::Odometry_",
          ("rt/odom", "nav_msgs::msg::dds_::Odometry_") in pubs)
    odom_pub = [p for p in res["publications"] if p["topic_name"] == "rt/odom"]
    check("rt/odom writer offers XCDR1 only",
          bool(odom_pub) and odom_pub[0]["qos"].get("data_representation") == ["XCDR1"],
          str(odom_pub[0]["qos"]) if odom_pub else "")

    print("selftest: ROS graph through ros_discovery_info")
    g = run_graph(types, dp_sub, 1.0)
    check("graph shows node /balanced", "/balanced" in g["nodes"], str(g["nodes"]))
    node = [n for p in g["participants"] for n in p["nodes"] if n["fqn"] == "/balanced"]
    if node:
        topics_of_node = sorted(e["topic_name"] for e in node[0]["publishers"])
        check("node /balanced publishes rt/odom", "rt/odom" in topics_of_node, str(topics_of_node))
    failed = [c for c in checks if not c["ok"]]
    if args.out:
        write_json({"checks": checks, "listen": res, "graph": g}, args.out)
    print(f"selftest: {len(checks) - len(failed)} passed, {len(failed)} failed")
    return 1 if failed else 0


# ---------------------------------------------------------------------------------------------
# command line

def main(argv=None) -> int:
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--domain", type=int, default=int(os.environ.get("ROS_DOMAIN_ID", "0")),
                        help="DDS domain id (default: $ROS_DOMAIN_ID or 0)")
    common.add_argument("--iface", metavar="IFACE",
                        help="restrict Cyclone DDS to this interface with multicast on it "
                             "allowed (sets CYCLONEDDS_URI), e.g. lo inside `unshare -n`")
    common.add_argument("--distro", choices=sorted(DISTROS), default="jazzy",
                        help="which ROS 2 message definitions rosbags provides (default jazzy)")

    p = argparse.ArgumentParser(prog="dds_peer.py", description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="cmd", required=True)

    s = sub.add_parser("listen", parents=[common],
                       help="subscribe to ROS topics for S seconds and write JSON")
    s.add_argument("--seconds", type=float, required=True)
    s.add_argument("--out", required=True, help="JSON file to write ('-' for stdout)")
    s.add_argument("--topics", default=",".join(DEFAULT_LISTEN_TOPICS),
                   help="comma-separated ROS topics; known: " + ", ".join(KNOWN_TOPICS)
                        + "; others as NAME=pkg/msg/Type (default: %(default)s)")
    s.set_defaults(fn=cmd_listen)

    s = sub.add_parser("publish", parents=[common],
                       help="publish geometry_msgs Twist or TwistStamped at a rate, then exit")
    s.add_argument("--topic", default="cmd_vel")
    g = s.add_mutually_exclusive_group(required=True)
    g.add_argument("--stamped", action="store_true", help="geometry_msgs/msg/TwistStamped")
    g.add_argument("--unstamped", action="store_true", help="geometry_msgs/msg/Twist")
    s.add_argument("--v", type=float, required=True, help="linear.x, m/s")
    s.add_argument("--w", type=float, required=True, help="angular.z, rad/s")
    s.add_argument("--rate", type=float, required=True, help="Hz")
    s.add_argument("--seconds", type=float, required=True)
    s.add_argument("--frame", default="base_link", help="header.frame_id (stamped)")
    s.add_argument("--stamp-offset-s", type=float, default=0.0,
                   help="header.stamp = now (CLOCK_REALTIME) + this (stamped)")
    s.add_argument("--nan", action="store_true", help="send NaN as linear.x")
    s.add_argument("--v-step", type=float, default=0.0, metavar="DV",
                   help="message k has linear.x = V + k*DV (each one told apart); the report "
                        "lists every send as [CLOCK_REALTIME ns, linear.x] under 'sends'")
    s.add_argument("--malformed", action="store_true",
                   help="send one byte under the type's DDS name: a payload that does not decode")
    s.add_argument("--wait-match", type=float, default=0.0, metavar="S",
                   help="first wait up to S seconds for a matching subscriber (default 0)")
    s.set_defaults(fn=cmd_publish)

    s = sub.add_parser("graph", parents=[common],
                       help="print the ROS graph (ros_discovery_info) as JSON")
    s.add_argument("--seconds", type=float, required=True)
    s.add_argument("--out", default="-", help="JSON file (default stdout)")
    s.set_defaults(fn=cmd_graph)

    s = sub.add_parser("mock-robot", parents=[common],
                       help="stand-in robot: publish odom/imu/cmd_vel_echo and announce a node")
    s.add_argument("--seconds", type=float, required=True)
    s.add_argument("--rate", type=float, default=20.0)
    s.add_argument("--node-name", default="balanced")
    s.add_argument("--namespace", default="/")
    s.set_defaults(fn=cmd_mock_robot)

    s = sub.add_parser("selftest", parents=[common],
                       help="publish and read back Odometry/Imu/Twist/TwistStamped in-process")
    s.add_argument("--seconds", type=float, default=2.0)
    s.add_argument("--out", help="also write the full JSON here")
    s.set_defaults(fn=cmd_selftest)

    s = sub.add_parser("cdr-check", parents=[common],
                       help="print the CDR bytes of a known Odometry and compare with rosbags")
    s.set_defaults(fn=cmd_cdr_check)

    args = p.parse_args(argv)
    if args.cmd == "selftest" and not args.iface:
        args.iface = "lo"  # an in-process check: keep its traffic on the loopback interface
    if getattr(args, "rate", 1.0) <= 0:
        p.error("--rate must be > 0")
    setup_network(args)
    return args.fn(args)


if __name__ == "__main__":
    sys.exit(main())
