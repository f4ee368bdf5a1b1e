#!/usr/bin/env python3
"""A third-party ROS 2 peer that speaks rmw_zenoh (Eclipse Zenoh), for end-to-end tests.

It is not a ROS 2 node and needs no ROS installation: it talks to a ROS 2 robot the way
rmw_zenoh_cpp (ROS 2 Jazzy) does on the wire.

* Data: ROS topic ``/odom`` of type ``nav_msgs/msg/Odometry`` is the Zenoh key expression
  ``<domain>/odom/nav_msgs::msg::dds_::Odometry_/RIHS01_<sha256>`` (the topic without its leading
  slash, the DDS type name, the RIHS01 type hash). The payload is CDR with the 4-byte
  encapsulation header ``00 01 00 00`` (CDR_LE), Zenoh encoding ``zenoh/bytes``.
* Every sample carries a 33-byte attachment: i64 LE sequence number, i64 LE source timestamp
  (ns, CLOCK_REALTIME), 0x10 (length 16, a LEB128 varint), the 16-byte publisher GID (what
  ``zenoh::ext::Serializer`` writes for int64, int64, std::array<uint8_t, 16>).
* The ROS graph is made of liveliness tokens ``@ros2_lv/<domain>/<zid>/<nid>/<eid>/<kind>/
  <enclave>/<namespace>/<node>[/<topic>/<type>/<hash>/<qos>]`` (one key expression)
  (kind NN node, MP publisher, MS subscriber, SS service, SC client; ``/`` inside a name is ``%``).
  See ``qos_to_keyexpr`` for the QoS field (rmw_zenoh_cpp src/detail/liveliness_utils.cpp).
* Message definitions, RIHS01 hashes and CDR come from PyPI ``rosbags`` (``rosbags.typesys``:
  ``typestore.hash_rihs01``, ``serialize_cdr``, ``deserialize_cdr``), Jazzy by default.

Subcommands: router, graph, listen, publish, hash-check, selftest (see --help of each, and
README.md). Needs: ``python3 -m pip install eclipse-zenoh==1.10.2 rosbags==0.11.9``
(deploy/ros/install-peers.sh).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import secrets
import signal
import socket
import struct
import sys
import threading
import time

# ---------------------------------------------------------------------------------------------
# Topics and their ROS types.

# The topics `listen` knows by name; any other topic can be given as NAME=pkg/msg/Type, or as
# NAME=auto (the type is then read off each sample's key expression).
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

DISTROS = {
    "humble": "ROS2_HUMBLE",
    "iron": "ROS2_IRON",
    "jazzy": "ROS2_JAZZY",
    "kilted": "ROS2_KILTED",
}

# RIHS01 hashes seen on the wire from the robot (hiroz, Jazzy definitions); `hash-check` checks
# that rosbags computes the same.
WIRE_HASHES = {
    "nav_msgs/msg/Odometry":
        "RIHS01_3cc97dc7fb7502f8714462c526d369e35b603cfc34d946e3f2eda2766dfec6e0",
    "geometry_msgs/msg/Twist":
        "RIHS01_9c45bf16fe0983d80e3cfe750d6835843d265a9a6c46bd2e609fcddde6fb8d2a",
}

BOGUS_HASH = "RIHS01_" + "0" * 64  # --wrong-hash: a peer built against another definition

ADMIN_SPACE = "@ros2_lv"
ENTITY_KINDS = {"NN": "node", "MP": "publisher", "MS": "subscriber",
                "SS": "service", "SC": "client"}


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


def data_keyexpr(domain: int, topic: str, ddstype: str, type_hash: str) -> str:
    """rmw_zenoh's TopicInfo key: `<domain>/<topic w/o leading+trailing slash>/<type>/<hash>`."""
    return f"{domain}/{topic.strip('/')}/{ddstype}/{type_hash}"


def mangle(name: str) -> str:
    return name.replace("/", "%")


def demangle(name: str) -> str:
    return name.replace("%", "/")


def node_fqn(namespace: str, name: str) -> str:
    return (namespace.rstrip("/") + "/" + name) if namespace not in ("", "/") else "/" + name


# ---------------------------------------------------------------------------------------------
# QoS in liveliness tokens, as rmw_zenoh_cpp writes it (liveliness_utils.cpp, qos_to_keyexpr):
#
#   <reliability>:<durability>:<history>,<depth>:<deadline s>,<deadline ns>:
#   <lifespan s>,<lifespan ns>:<liveliness>,<lease s>,<lease ns>
#
# Each value is the number of the rmw enum (rmw/types.h) or, when it equals rmw_zenoh's default
# (qos.cpp), left empty. So `::,10:,:,:,,` is reliable, volatile, keep_last, depth 10, infinite
# deadline/lifespan/lease, automatic liveliness.

RELIABILITY = {0: "system_default", 1: "reliable", 2: "best_effort", 3: "unknown",
               4: "best_available"}
DURABILITY = {0: "system_default", 1: "transient_local", 2: "volatile", 3: "unknown",
              4: "best_available"}
HISTORY = {0: "system_default", 1: "keep_last", 2: "keep_all", 3: "unknown"}
LIVELINESS = {0: "system_default", 1: "automatic", 2: "manual_by_node", 3: "manual_by_topic",
              4: "unknown", 5: "best_available"}

INFINITE_SEC, INFINITE_NSEC = 9223372036, 854775807  # RMW_DURATION_INFINITE

# rmw_zenoh_cpp's defaults (qos.cpp). Before rmw_zenoh PR #521 (March 2025, backported to Jazzy)
# the default durability, i.e. an empty durability field, was transient_local.
RMW_ZENOH_DEFAULT_QOS = {
    "reliability": 1, "durability": 2, "history": 1, "depth": 42,
    "deadline": (INFINITE_SEC, INFINITE_NSEC), "lifespan": (INFINITE_SEC, INFINITE_NSEC),
    "liveliness": 1, "liveliness_lease_duration": (INFINITE_SEC, INFINITE_NSEC),
}
QOS_DEFAULTS_NOTE = ("empty fields decoded with rmw_zenoh_cpp's defaults (qos.cpp): reliable, "
                     "volatile, keep_last, depth 42, infinite deadline/lifespan/lease, automatic "
                     "liveliness; rmw_zenoh before PR #521 (2025-03) meant transient_local by an "
                     "empty durability")


def qos_to_keyexpr(reliability: int = 1, durability: int = 2, history: int = 1, depth: int = 10,
                   deadline=(INFINITE_SEC, INFINITE_NSEC),
                   lifespan=(INFINITE_SEC, INFINITE_NSEC), liveliness: int = 1,
                   lease=(INFINITE_SEC, INFINITE_NSEC)) -> str:
    """The QoS field of a liveliness token, exactly as rmw_zenoh_cpp's qos_to_keyexpr."""
    d = RMW_ZENOH_DEFAULT_QOS

    def f(value, default):
        return "" if value == default else str(value)

    return (f(reliability, d["reliability"]) + ":" + f(durability, d["durability"]) + ":"
            + f(history, d["history"]) + "," + f(depth, d["depth"]) + ":"
            + f(deadline[0], d["deadline"][0]) + "," + f(deadline[1], d["deadline"][1]) + ":"
            + f(lifespan[0], d["lifespan"][0]) + "," + f(lifespan[1], d["lifespan"][1]) + ":"
            + f(liveliness, d["liveliness"]) + ","
            + f(lease[0], d["liveliness_lease_duration"][0]) + ","
            + f(lease[1], d["liveliness_lease_duration"][1]))


def decode_qos(raw: str) -> dict:
    """The QoS field of a token decoded as far as it goes. `valid` says whether rmw_zenoh_cpp's
    keyexpr_to_qos would accept it (6 ':' parts; 2, 2, 2, 3 ',' components; known enums)."""
    out: dict = {"defaulted": [], "errors": []}
    d = RMW_ZENOH_DEFAULT_QOS
    parts = raw.split(":")
    if len(parts) < 6:
        out["errors"].append(f"{len(parts)} ':'-separated parts, expected 6")
    parts += [""] * (6 - len(parts))

    def comps(i, n):
        c = parts[i].split(",")
        if len(c) < n:
            out["errors"].append(f"part {i} {parts[i]!r} has {len(c)} ','-components, "
                                 f"expected {n}")
        return c + [""] * (n - len(c))

    def enum(name, text, table):
        if text == "":
            out["defaulted"].append(name)
            return table[d[name]]
        try:
            return table.get(int(text), f"?{text}")
        except ValueError:
            out["errors"].append(f"{name}: not a number: {text!r}")
            return f"?{text}"

    def number(name, text, default):
        if text == "":
            out["defaulted"].append(name)
            return default
        try:
            return int(text)
        except ValueError:
            out["errors"].append(f"{name}: not a number: {text!r}")
            return None

    def duration(name, pair_texts, default):
        sec = number(name + ".sec", pair_texts[0], default[0])
        nsec = number(name + ".nsec", pair_texts[1], default[1])
        return {"sec": sec, "nsec": nsec,
                "infinite": sec == INFINITE_SEC and nsec == INFINITE_NSEC}

    out["reliability"] = enum("reliability", parts[0], RELIABILITY)
    out["durability"] = enum("durability", parts[1], DURABILITY)
    hist = comps(2, 2)
    out["history"] = enum("history", hist[0], HISTORY)
    out["depth"] = number("depth", hist[1], d["depth"])
    out["deadline"] = duration("deadline", comps(3, 2), d["deadline"])
    out["lifespan"] = duration("lifespan", comps(4, 2), d["lifespan"])
    live = comps(5, 3)
    out["liveliness"] = enum("liveliness", live[0], LIVELINESS)
    out["liveliness_lease_duration"] = duration("liveliness_lease_duration", live[1:3],
                                                d["liveliness_lease_duration"])
    out["valid"] = not out["errors"] and not any(
        isinstance(out[k], str) and out[k].startswith("?")
        for k in ("reliability", "durability", "history", "liveliness"))
    return out


# ---------------------------------------------------------------------------------------------
# Liveliness tokens.

def parse_token(key: str) -> dict:
    """A liveliness token key expression as a dict (lenient: `errors` lists what is off)."""
    parts = key.split("/")
    e: dict = {"key": key, "errors": []}
    if len(parts) < 9 or parts[0] != ADMIN_SPACE:
        e["errors"].append(f"not an rmw_zenoh token ({len(parts)} parts, need >= 9 "
                           f"starting with {ADMIN_SPACE})")
        return e
    e["domain"] = int(parts[1]) if parts[1].isdigit() else parts[1]
    e["zid"], e["nid"], e["eid"] = parts[2], parts[3], parts[4]
    e["kind"] = parts[5]
    e["kind_name"] = ENTITY_KINDS.get(parts[5])
    if e["kind_name"] is None:
        e["errors"].append(f"unknown entity kind {parts[5]!r}")
    e["enclave"] = demangle(parts[6])
    e["namespace"] = demangle(parts[7])
    e["node"] = demangle(parts[8])
    e["node_fqn"] = node_fqn(e["namespace"], e["node"])
    if parts[5] == "NN":
        if len(parts) > 9:
            e["errors"].append(f"node token with {len(parts) - 9} extra part(s)")
        return e
    if len(parts) < 13:
        e["errors"].append(f"entity token with {len(parts)} parts, expected 13")
    rest = parts[9:] + [""] * max(0, 13 - len(parts))
    if len(parts) > 13:
        e["errors"].append(f"entity token with {len(parts)} parts, expected 13")
    e["topic"] = demangle(rest[0])
    e["type"] = demangle(rest[1])
    e["ros_type"] = dds_type_to_ros(e["type"])
    e["hash"] = demangle(rest[2])
    e["qos_raw"] = "/".join(rest[3:])
    e["qos"] = decode_qos(e["qos_raw"])
    return e


def make_token(domain: int, zid: str, nid, eid, kind: str, enclave: str, namespace: str,
               node: str, topic: str | None = None, ddstype: str | None = None,
               type_hash: str | None = None, qos: str | None = None) -> str:
    parts = [ADMIN_SPACE, str(domain), zid, str(nid), str(eid), kind, mangle(enclave),
             mangle(namespace), mangle(node)]
    if kind != "NN":
        parts += [mangle(topic), mangle(ddstype), mangle(type_hash), qos]
    return "/".join(parts)


# ---------------------------------------------------------------------------------------------
# The per-sample attachment.

def pack_attachment(seq: int, source_ns: int, gid: bytes) -> bytes:
    """33 bytes: i64 LE seq | i64 LE source timestamp ns | 0x10 | 16-byte gid."""
    if len(gid) != 16:
        raise ValueError("gid must be 16 bytes")
    return struct.pack("<qqB16s", seq, source_ns, 16, gid)


def unpack_attachment(raw: bytes | None) -> dict:
    if raw is None:
        return {"present": False, "error": "no attachment"}
    out = {"present": True, "size": len(raw)}
    if len(raw) < 17:
        out["error"] = f"attachment of {len(raw)} bytes, expected 33"
        out["raw_hex"] = raw.hex()
        return out
    seq, src = struct.unpack_from("<qq", raw, 0)
    out["seq"], out["source_timestamp_ns"] = seq, src
    n, pos = 0, 16
    shift = 0
    while pos < len(raw):  # LEB128 length of the gid
        b = raw[pos]
        pos += 1
        n |= (b & 0x7F) << shift
        shift += 7
        if not b & 0x80:
            break
    gid = raw[pos:pos + n]
    out["gid_length"] = n
    out["gid"] = gid.hex()
    if len(raw) != 33 or n != 16 or len(gid) != n:
        out["error"] = f"attachment of {len(raw)} bytes with gid length {n}, expected 33/16"
        out["raw_hex"] = raw.hex()
    return out


def encapsulation_name(hdr: bytes) -> str:
    return {
        b"\x00\x00": "CDR_BE", b"\x00\x01": "CDR_LE",
        b"\x00\x02": "PL_CDR_BE", b"\x00\x03": "PL_CDR_LE",
        b"\x00\x06": "CDR2_BE", b"\x00\x07": "CDR2_LE",
        b"\x00\x08": "D_CDR2_BE", b"\x00\x09": "D_CDR2_LE",
        b"\x00\x0a": "PL_CDR2_BE", b"\x00\x0b": "PL_CDR2_LE",
    }.get(bytes(hdr[:2]), "unknown")


# ---------------------------------------------------------------------------------------------
# JSON helpers.

def json_float(x: float):
    """JSON has no NaN/Infinity: non-finite floats become the strings NaN, Infinity, -Infinity."""
    if math.isnan(x):
        return "NaN"
    if math.isinf(x):
        return "Infinity" if x > 0 else "-Infinity"
    return x


def write_json(obj, path: str | None) -> None:
    text = json.dumps(obj, indent=1, allow_nan=False)
    if path in (None, "-"):
        print(text, flush=True)
    else:
        tmp = path + ".tmp"
        with open(tmp, "w") as f:
            f.write(text + "\n")
        os.replace(tmp, path)


def print_line(obj) -> None:
    print(json.dumps(obj, allow_nan=False), flush=True)


# ---------------------------------------------------------------------------------------------
# ROS types through rosbags: RIHS01 hashes, CDR, nested dicts.

class RosTypes:
    def __init__(self, distro: str = "jazzy"):
        from rosbags.interfaces import Nodetype
        from rosbags.typesys import Stores, get_typestore
        self.distro = distro
        self.NT = Nodetype
        self.store = get_typestore(getattr(Stores, DISTROS[distro]))
        self._hashes: dict = {}

    def has(self, rostype: str) -> bool:
        return rostype in self.store.fielddefs

    def hash(self, rostype: str) -> str:
        """RIHS01_<sha256 hex> of the type, computed by rosbags from its definition."""
        if rostype not in self._hashes:
            if not self.has(rostype):
                raise KeyError(f"rosbags ({self.distro}) has no definition for {rostype}")
            self._hashes[rostype] = self.store.hash_rihs01(rostype)
        return self._hashes[rostype]

    def _fields(self, rostype: str):
        """[(ros field name, python attribute, (nodetype, arg))]."""
        cls = self.store.types[rostype]
        attrs = [f.name for f in dataclasses.fields(cls) if f.name != "__msgtype__"]
        fdefs = self.store.fielddefs[rostype][1]
        return [(fname, attr, desc) for (fname, desc), attr in zip(fdefs, attrs)]

    # -- nested dicts -> rosbags objects ------------------------------------------------------
    _NP = {"bool": "bool", "byte": "uint8", "char": "uint8", "int8": "int8", "uint8": "uint8",
           "int16": "int16", "uint16": "uint16", "int32": "int32", "uint32": "uint32",
           "int64": "int64", "uint64": "uint64", "float32": "float32", "float64": "float64"}

    def _base(self, tname: str, value):
        if value is None:
            return "" if tname == "string" else False if tname == "bool" else (
                0.0 if tname.startswith("float") else 0)
        if tname.startswith("float"):
            return float(value)
        if tname == "bool":
            return bool(value)
        if tname == "string":
            return str(value)
        return int(value)

    def _value(self, desc, value):
        import numpy as np
        NT = self.NT
        kind, arg = desc
        if kind == NT.BASE:
            return self._base(arg[0], value)
        if kind == NT.NAME:
            return self.make(arg, value or {})
        (subkind, subarg), n = arg
        if value is None:
            value = [None] * n if kind == NT.ARRAY else []
        if kind == NT.ARRAY and len(value) != n:
            raise ValueError(f"fixed array needs {n} elements, got {len(value)}")
        if subkind == NT.BASE and subarg[0] in self._NP:
            return np.array([self._base(subarg[0], v) for v in value],
                            dtype=self._NP[subarg[0]])
        return [self._value((subkind, subarg), v) for v in value]

    def make(self, rostype: str, plain: dict | None = None):
        """A rosbags message object from nested dicts (missing fields are zero/empty)."""
        plain = plain or {}
        fields = self._fields(rostype)
        unknown = set(plain) - {f for f, _, _ in fields}
        if unknown:
            raise KeyError(f"{rostype} has no field(s) {sorted(unknown)}")
        kwargs = {attr: self._value(desc, plain.get(fname)) for fname, attr, desc in fields}
        return self.store.types[rostype](**kwargs)

    def serialize(self, rostype: str, plain: dict) -> bytes:
        """CDR, little endian, with the 4-byte encapsulation header 00 01 00 00."""
        return bytes(self.store.serialize_cdr(self.make(rostype, plain), rostype,
                                              little_endian=True))

    # -- rosbags objects -> nested dicts ------------------------------------------------------
    def _plain(self, desc, value):
        NT = self.NT
        kind, arg = desc
        if kind == NT.BASE:
            return json_float(value) if isinstance(value, float) else value
        if kind == NT.NAME:
            return self.to_plain(arg, value)
        sub, _n = arg
        if sub[0] == NT.BASE:
            items = value.tolist() if hasattr(value, "tolist") else list(value)
            return [json_float(v) if isinstance(v, float) else v for v in items]
        return [self._plain(sub, v) for v in value]

    def to_plain(self, rostype: str, obj) -> dict:
        return {fname: self._plain(desc, getattr(obj, attr))
                for fname, attr, desc in self._fields(rostype)}

    def deserialize(self, rostype: str, data: bytes) -> dict:
        return self.to_plain(rostype, self.store.deserialize_cdr(data, rostype))


def twist_plain(v: float, w: float, nan: bool) -> dict:
    return {"linear": {"x": float("nan") if nan else v, "y": 0.0, "z": 0.0},
            "angular": {"x": 0.0, "y": 0.0, "z": w}}


def stamp_plain(ns: int) -> dict:
    return {"sec": ns // 1_000_000_000, "nanosec": ns % 1_000_000_000}


# ---------------------------------------------------------------------------------------------
# Zenoh sessions.

STOP = threading.Event()  # set by SIGTERM/SIGINT: every loop ends early and reports


def zenoh_config(args, mode: str | None = None):
    import zenoh
    mode = mode or args.mode
    c = zenoh.Config()
    c.insert_json5("mode", json.dumps(mode))
    if args.connect:
        c.insert_json5("connect/endpoints", json.dumps(args.connect))
    if args.listen:
        c.insert_json5("listen/endpoints", json.dumps(args.listen))
    elif args.no_scouting and mode != "router":
        # Nobody can learn a random port without scouting: do not open one.
        c.insert_json5("listen/endpoints", "[]")
    if args.no_scouting or args.no_multicast:
        c.insert_json5("scouting/multicast/enabled", "false")
    if args.no_scouting:
        c.insert_json5("scouting/gossip/enabled", "false")
    return c


def open_session(args, mode: str | None = None):
    import zenoh
    try:
        return zenoh.open(zenoh_config(args, mode))
    except Exception as e:  # e.g. a client whose router is not up
        print(json.dumps({"error": f"zenoh.open failed: {type(e).__name__}: {e}",
                          "mode": mode or args.mode, "connect": args.connect,
                          "listen": args.listen}), file=sys.stderr, flush=True)
        sys.exit(2)


class PeerNode:
    """This peer as a ROS node: a NN token, and MP/MS tokens for its endpoints."""

    def __init__(self, session, domain: int, name: str, namespace: str = "/",
                 enclave: str = "/", announce: bool = True):
        self.session, self.domain = session, domain
        self.zid = str(session.zid())
        self.name, self.namespace, self.enclave = name, namespace, enclave
        self.announce = announce
        self.node_id = 0
        self._next_id = 1
        self.tokens = []  # (key, LivelinessToken)
        if announce:
            self._declare(make_token(domain, self.zid, self.node_id, self.node_id, "NN",
                                     enclave, namespace, name))

    def _declare(self, key: str) -> str:
        self.tokens.append((key, self.session.liveliness().declare_token(key)))
        return key

    def endpoint(self, kind: str, topic: str, ddstype: str, type_hash: str, qos: str) -> str:
        eid = self._next_id
        self._next_id += 1
        key = make_token(self.domain, self.zid, self.node_id, eid, kind, self.enclave,
                         self.namespace, self.name, "/" + topic.strip("/"), ddstype,
                         type_hash, qos)
        return self._declare(key) if self.announce else key

    def undeclare(self) -> None:
        for _key, tok in reversed(self.tokens):
            try:
                tok.undeclare()
            except Exception:
                pass
        self.tokens.clear()


# ---------------------------------------------------------------------------------------------
# The ROS graph from liveliness tokens.

class Graph:
    """Liveliness tokens under @ros2_lv/<domain>/**: a get, and a subscriber (with history) that
    also sees tokens appear and disappear later."""

    def __init__(self, session, domain: int, types: RosTypes, get_timeout: float = 2.0):
        self.session, self.domain, self.types = session, domain, types
        self.self_zid = str(session.zid())
        self.selector = f"{ADMIN_SPACE}/{domain}/**"
        self.lock = threading.Lock()
        self.entries: dict = {}
        self.get_replies = 0
        self.get_done = threading.Event()
        lv = session.liveliness()
        self.sub = lv.declare_subscriber(self.selector, self._on_sample, history=True)
        lv.get(self.selector, self._on_reply, timeout=get_timeout)

    def _seen(self, key: str, alive: bool, via: str) -> None:
        now_mono, now_real = time.monotonic_ns(), time.time_ns()
        with self.lock:
            e = self.entries.get(key)
            if e is None:
                if not alive:
                    return
                e = parse_token(key)
                e["local"] = e.get("zid") == self.self_zid
                e["first_seen_monotonic_ns"] = now_mono
                e["first_seen_realtime_ns"] = now_real
                e["seen_via"] = []
                self._check_hash(e)
                self.entries[key] = e
            if via not in e["seen_via"]:
                e["seen_via"].append(via)
            if alive:
                e["alive"] = True
            elif e.get("alive"):
                e["alive"] = False
                e["dropped_monotonic_ns"] = now_mono
                e["dropped_realtime_ns"] = now_real

    def _on_sample(self, sample) -> None:
        import zenoh
        self._seen(str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT, "subscriber")

    def _on_reply(self, reply) -> None:
        ok = reply.ok
        if ok is not None:
            self.get_replies += 1
            self._seen(str(ok.key_expr), True, "get")

    def _check_hash(self, e: dict) -> None:
        """The token's type hash against rosbags' RIHS01 of that type (publishers/subscribers)."""
        if e.get("kind") not in ("MP", "MS"):
            return
        rostype = e.get("ros_type")
        e["rosbags_hash"] = None
        e["hash_matches"] = None
        if rostype and self.types.has(rostype):
            e["rosbags_hash"] = self.types.hash(rostype)
            e["hash_matches"] = e["rosbags_hash"] == e.get("hash")
        else:
            e["hash_error"] = f"rosbags ({self.types.distro}) has no definition for " \
                              f"{rostype or e.get('type')}"

    def alive(self, kind: str | None = None) -> list:
        with self.lock:
            return [dict(e) for e in self.entries.values()
                    if e.get("alive") and (kind is None or e.get("kind") == kind)]

    def find(self, kind: str, topic: str, ddstype: str | None = None,
             include_dropped: bool = False) -> list:
        t = "/" + topic.strip("/")
        with self.lock:
            return [dict(e) for e in self.entries.values()
                    if e.get("kind") == kind and (include_dropped or e.get("alive"))
                    and e.get("topic") == t and (ddstype is None or e.get("type") == ddstype)]

    def result(self) -> dict:
        with self.lock:
            entries = sorted((dict(e) for e in self.entries.values()),
                             key=lambda e: (e.get("kind", ""), e.get("topic", ""), e["key"]))
        alive = [e for e in entries if e.get("alive")]

        def of(kind):
            return [e for e in alive if e.get("kind") == kind]

        nodes = sorted({e["node_fqn"] for e in of("NN")})
        node_details = []
        for n in of("NN"):
            mine = [e for e in alive if e.get("kind") != "NN" and e.get("zid") == n["zid"]
                    and e.get("nid") == n["nid"] and e.get("node_fqn") == n["node_fqn"]]
            node_details.append({
                "fqn": n["node_fqn"], "namespace": n["namespace"], "name": n["node"],
                "enclave": n["enclave"], "zid": n["zid"], "nid": n["nid"], "local": n["local"],
                "publishers": sorted(e["topic"] for e in mine if e["kind"] == "MP"),
                "subscribers": sorted(e["topic"] for e in mine if e["kind"] == "MS"),
                "services": sorted(e["topic"] for e in mine if e["kind"] == "SS"),
                "clients": sorted(e["topic"] for e in mine if e["kind"] == "SC"),
            })
        nn_keys = {(e["zid"], e["nid"], e["node_fqn"]) for e in of("NN")}
        orphans = sorted({e["node_fqn"] for e in alive if e.get("kind") not in (None, "NN")
                          and "node_fqn" in e
                          and (e["zid"], e["nid"], e["node_fqn"]) not in nn_keys})
        return {
            "self_zid": self.self_zid,
            "selector": self.selector,
            "nodes": nodes,                       # what `ros2 node list` would print
            "node_details": node_details,
            "publishers": of("MP"),
            "subscribers": of("MS"),
            "services": of("SS"),
            "clients": of("SC"),
            "nodes_without_node_token": orphans,
            "dropped": [e for e in entries if not e.get("alive")],
            "parse_errors": [{"key": e["key"], "errors": e["errors"]}
                             for e in entries if e.get("errors")],
            "get_replies": self.get_replies,
            "qos_defaults": QOS_DEFAULTS_NOTE,
        }

    def close(self) -> None:
        try:
            self.sub.undeclare()
        except Exception:
            pass


def wait_until(pred, timeout_s: float, step: float = 0.02):
    deadline = time.monotonic() + timeout_s
    while True:
        r = pred()
        if r or time.monotonic() >= deadline or STOP.is_set():
            return r
        STOP.wait(step)


# ---------------------------------------------------------------------------------------------
# router

def cmd_router(args) -> int:
    session = open_session(args, "router")
    print_line({"ready": True, "zid": str(session.zid()), "mode": "router",
                "listen": args.listen or ["tcp/[::]:7447 (zenoh default)"],
                "connect": args.connect, "scouting": not args.no_scouting})
    if args.seconds > 0:
        STOP.wait(args.seconds)
    else:
        while not STOP.is_set():
            STOP.wait(1.0)
    session.close()
    return 0


# ---------------------------------------------------------------------------------------------
# graph

def cmd_graph(args) -> int:
    types = RosTypes(args.distro)
    session = open_session(args)
    start_real = time.time_ns()
    g = Graph(session, args.domain, types, get_timeout=min(max(args.seconds, 0.1), 5.0))
    STOP.wait(args.seconds)
    result = {"tool": "zenoh_peer graph", "domain": args.domain, "seconds": args.seconds,
              "started_realtime_ns": start_real, "ended_realtime_ns": time.time_ns(),
              "mode": args.mode, "connect": args.connect}
    result.update(g.result())
    g.close()
    session.close()
    write_json(result, args.out)
    return 0


# ---------------------------------------------------------------------------------------------
# listen

def parse_topic_specs(spec: str):
    """'odom,imu,cmd_vel=geometry_msgs/msg/TwistStamped,x=auto' -> [(label, topic, ros type or
    None)]; a topic named twice (with two types: two Zenoh keys) is labelled NAME=TYPE."""
    out = []
    for item in [s.strip() for s in spec.split(",") if s.strip()]:
        if "=" in item:
            name, rostype = (s.strip() for s in item.split("=", 1))
            rostype = None if rostype == "auto" else rostype
        else:
            name = item
            base = item.strip("/").split("/")[-1]
            if base not in KNOWN_TOPICS:
                raise SystemExit(f"zenoh_peer: unknown topic {item!r}: give its type as "
                                 f"{item}=pkg/msg/Type or {item}=auto "
                                 f"(known: {', '.join(KNOWN_TOPICS)})")
            rostype = KNOWN_TOPICS[base]
        out.append([name.strip("/"), name.strip("/"), rostype])
    names = [o[1] for o in out]
    for o in out:
        if names.count(o[1]) > 1 and o[2] is not None and o[2] != KNOWN_TOPICS.get(o[1]):
            o[0] = f"{o[1]}={o[2]}"
    labels = [o[0] for o in out]
    if len(set(labels)) != len(labels):
        raise SystemExit(f"zenoh_peer: a topic is listed twice: {spec}")
    return [tuple(o) for o in out]


class TopicListener:
    """One Zenoh subscriber on a ROS topic's data key; samples are stored as they arrive
    (with their receive times) and decoded later, off Zenoh's callback thread."""

    def __init__(self, types: RosTypes, session, domain: int, label: str, topic: str,
                 rostype: str | None, wildcard: bool):
        self.types, self.label, self.topic, self.rostype = types, label, topic, rostype
        self.ddstype = ros_type_to_dds(rostype) if rostype else None
        self.type_hash = types.hash(rostype) if rostype else None
        self.expected_key = (data_keyexpr(domain, topic, self.ddstype, self.type_hash)
                             if rostype else None)
        self.key = self.expected_key if rostype and not wildcard else \
            f"{domain}/{topic.strip('/')}/*/*"
        self.raw: list = []
        self.transient_local = topic.split("/")[-1] == "tf_static"
        self.sub = None
        if self.transient_local:
            # rmw_zenoh: a transient-local subscription is a zenoh-ext AdvancedSubscriber that
            # queries the history of (late-joining) AdvancedPublishers with a cache.
            try:
                from zenoh import ext
                self.sub = ext.declare_advanced_subscriber(
                    session, self.key, self._on_sample,
                    history=ext.HistoryConfig(detect_late_publishers=True, max_samples=100),
                    subscriber_detection=True)
                self.kind = "advanced (history)"
            except Exception as e:  # no zenoh.ext: a plain subscriber
                self.kind = f"plain (advanced subscriber failed: {type(e).__name__}: {e})"
        if self.sub is None:
            self.sub = session.declare_subscriber(self.key, self._on_sample)
            self.kind = getattr(self, "kind", "plain")
        self.messages: list = []
        self.decode_errors = 0
        self.attachment_errors = 0

    def _on_sample(self, sample) -> None:
        mono, real = time.monotonic_ns(), time.time_ns()
        att = sample.attachment
        self.raw.append((mono, real, str(sample.key_expr), sample.payload.to_bytes(),
                         att.to_bytes() if att is not None else None, str(sample.encoding),
                         str(sample.kind)))

    def decode(self) -> None:
        pending, self.raw = self.raw, []
        for mono, real, key, data, att, enc, kind in pending:
            parts = key.split("/")
            key_type = parts[-2] if len(parts) >= 4 else None
            key_hash = parts[-1] if len(parts) >= 4 else None
            entry = {
                "recv_monotonic_ns": mono,
                "recv_realtime_ns": real,
                "key_expr": key,
                "key_matches": key == self.expected_key if self.expected_key else None,
                "size": len(data),
                "encapsulation": data[:2].hex(),
                "encapsulation_name": encapsulation_name(data[:2]),
                "encapsulation_header": data[:4].hex(),
                "zenoh_encoding": enc,
                "attachment": unpack_attachment(att),
            }
            if kind != "SampleKind.PUT":
                entry["sample_kind"] = kind
            a = entry["attachment"]
            entry["source_timestamp_ns"] = a.get("source_timestamp_ns")
            if "error" in a:
                self.attachment_errors += 1
            rostype = self.rostype or (dds_type_to_ros(key_type) if key_type else None)
            if self.rostype is None:
                entry["ros_type"] = rostype
                entry["type_hash"] = key_hash
                if rostype and self.types.has(rostype):
                    entry["hash_matches"] = self.types.hash(rostype) == key_hash
            try:
                if not rostype:
                    raise ValueError(f"no ROS type in key {key}")
                entry["data"] = self.types.deserialize(rostype, data)
            except Exception as e:  # a mismatched or malformed payload: record it, keep going
                self.decode_errors += 1
                entry["decode_error"] = f"{type(e).__name__}: {e}"
                entry["raw_hex"] = data[:256].hex()
            self.messages.append(entry)

    def summary(self, graph: Graph | None) -> dict:
        out = {
            "ros_topic": "/" + self.topic,
            "key_expr": self.key,
            "expected_key_expr": self.expected_key,
            "ros_type": self.rostype,
            "dds_type": self.ddstype,
            "type_hash": self.type_hash,
            "subscriber": self.kind,
            "count": len(self.messages),
            "decode_errors": self.decode_errors,
            "attachment_errors": self.attachment_errors,
        }
        if graph is not None:
            # Every publisher seen during the run (`alive` false: its token went away).
            pubs = graph.find("MP", self.topic, include_dropped=True)
            out["publishers"] = [{k: e.get(k) for k in (
                "node_fqn", "zid", "type", "hash", "hash_matches", "qos_raw", "qos", "local",
                "alive")} for e in pubs]
            out["matched_publishers"] = len([
                e for e in pubs if self.ddstype is None
                or (e.get("type") == self.ddstype and e.get("hash") == self.type_hash)])
        out["messages"] = self.messages
        return out


def run_listen(types: RosTypes, session, args, specs, seconds: float, node_name: str,
               announce: bool, on_tick=None, graph: Graph | None = None) -> dict:
    own_graph = graph is None
    if graph is None:
        graph = Graph(session, args.domain, types, get_timeout=min(max(seconds, 0.1), 5.0))
    node = PeerNode(session, args.domain, node_name, getattr(args, "namespace", "/"),
                    announce=announce)
    listeners = []
    for label, topic, rostype in specs:
        lst = TopicListener(types, session, args.domain, label, topic, rostype,
                            getattr(args, "wildcard", False))
        listeners.append(lst)
        if rostype:
            # A best-effort, volatile, keep-last-100 reader (matches any publisher).
            lst.token = node.endpoint("MS", topic, lst.ddstype, lst.type_hash,
                                      qos_to_keyexpr(reliability=2, depth=100))
    start_mono, start_real = time.monotonic_ns(), time.time_ns()
    deadline = time.monotonic() + seconds
    while not STOP.is_set():
        now = time.monotonic()
        if now >= deadline:
            break
        if on_tick is not None:
            on_tick()
            STOP.wait(0.002)
        else:
            STOP.wait(min(0.05, deadline - now))
        for lst in listeners:
            lst.decode()
    end_mono, end_real = time.monotonic_ns(), time.time_ns()
    for lst in listeners:
        try:
            lst.sub.undeclare()
        except Exception:
            pass
        lst.decode()
    g = graph.result()
    result = {
        "tool": "zenoh_peer listen",
        "domain": args.domain,
        "seconds": seconds,
        "started_monotonic_ns": start_mono,
        "started_realtime_ns": start_real,
        "ended_monotonic_ns": end_mono,
        "ended_realtime_ns": end_real,
        "self_zid": str(session.zid()),
        "self_node": node_fqn(node.namespace, node.name) if announce else None,
        "mode": args.mode,
        "connect": args.connect,
        "topics": {lst.label: lst.summary(graph) for lst in listeners},
        "counts": {lst.label: len(lst.messages) for lst in listeners},
        "graph": g,
    }
    node.undeclare()
    if own_graph:
        graph.close()
    return result


def cmd_listen(args) -> int:
    types = RosTypes(args.distro)
    specs = parse_topic_specs(args.topics)
    for _label, _topic, rostype in specs:
        if rostype and not types.has(rostype):
            raise SystemExit(f"zenoh_peer: rosbags ({args.distro}) has no type {rostype}")
    session = open_session(args)
    result = run_listen(types, session, args, specs, args.seconds,
                        args.node_name or "zenoh_peer_listener", not args.no_tokens)
    session.close()
    write_json(result, args.out)
    counts = ", ".join(f"{k}={v}" for k, v in result["counts"].items())
    others = [n for n in result["graph"]["nodes"] if n != result["self_node"]]
    print(f"zenoh_peer listen: {counts}; ROS nodes seen: {', '.join(others) or 'none'}; "
          f"wrote {args.out}", file=sys.stderr if args.out == "-" else sys.stdout, flush=True)
    return 0


# ---------------------------------------------------------------------------------------------
# publish

def cmd_publish(args) -> int:
    types = RosTypes(args.distro)
    rostype = "geometry_msgs/msg/TwistStamped" if args.stamped else "geometry_msgs/msg/Twist"
    ddstype = ros_type_to_dds(rostype)
    type_hash = BOGUS_HASH if args.wrong_hash else types.hash(rostype)
    key = data_keyexpr(args.domain, args.topic, ddstype, type_hash)
    session = open_session(args)
    graph = Graph(session, args.domain, types, get_timeout=max(args.wait_match, 1.0))
    node = PeerNode(session, args.domain, args.node_name or "zenoh_peer", args.namespace,
                    announce=not args.no_tokens)
    # ROS 2's default publisher profile: reliable, volatile, keep-last 10.
    token = node.endpoint("MP", args.topic, ddstype, type_hash, qos_to_keyexpr(depth=10))
    publisher = session.declare_publisher(key, encoding="zenoh/bytes")
    gid = secrets.token_bytes(16)
    # rosbags compiles its serializer on first use (~150 ms): not in the timed loop.
    types.serialize(rostype, {"header": {}, "twist": {}} if args.stamped else {})

    def ms_tokens():
        return graph.find("MS", args.topic, ddstype)

    matched_tokens = []
    zenoh_matching_at_start = None
    if args.wait_match > 0:
        matched_tokens = wait_until(ms_tokens, args.wait_match) or []
        if matched_tokens:
            # The subscriber is there; give Zenoh a moment to route its declaration to us.
            wait_until(lambda: publisher.matching_status.matching, 0.2)
            STOP.wait(0.2)
        zenoh_matching_at_start = publisher.matching_status.matching
    period = 1.0 / args.rate
    start = time.monotonic()
    end = start + args.seconds
    sent = 0
    offset_ns = int(round(args.stamp_offset_s * 1e9))
    first_real = last_real = None
    sends = []
    zenoh_matching_ever = False
    while not STOP.is_set():
        due = start + sent * period
        now = time.monotonic()
        if due >= end:
            break
        if due > now:
            STOP.wait(due - now)
            if STOP.is_set():
                break
        v = args.v + sent * args.v_step
        real = time.time_ns()
        if args.malformed:
            payload = b"\x00\x01\x00\x00\x07"  # the CDR header and one byte: does not decode
        elif args.stamped:
            payload = types.serialize(rostype, {
                "header": {"stamp": stamp_plain(real + offset_ns), "frame_id": args.frame},
                "twist": twist_plain(v, args.w, args.nan)})
        else:
            payload = types.serialize(rostype, twist_plain(v, args.w, args.nan))
        publisher.put(payload, attachment=pack_attachment(sent + 1, real, gid))
        if args.v_step:
            sends.append([real, v])
        first_real = first_real or real
        last_real = real
        sent += 1
        zenoh_matching_ever = zenoh_matching_ever or publisher.matching_status.matching
    STOP.wait(0.2)  # let the last samples leave before the session closes
    if not matched_tokens:
        matched_tokens = ms_tokens()
    report = {
        "sent": sent, "key": key, "topic": "/" + args.topic.strip("/"), "type": ddstype,
        "ros_type": rostype, "type_hash": type_hash, "wrong_hash": args.wrong_hash,
        "rate_hz": args.rate, "seconds": args.seconds, "v": args.v, "w": args.w,
        "nan": args.nan, "stamped": args.stamped, "stamp_offset_s": args.stamp_offset_s,
        "frame": args.frame if args.stamped else None, "malformed": args.malformed,
        "first_send_realtime_ns": first_real, "last_send_realtime_ns": last_real,
        "matched": bool(matched_tokens),
        "matched_subscribers": [{"node_fqn": e.get("node_fqn"), "zid": e.get("zid"),
                                 "hash": e.get("hash"), "hash_equal": e.get("hash") == type_hash,
                                 "qos_raw": e.get("qos_raw"), "local": e.get("local")}
                                for e in matched_tokens],
        "zenoh_matching_at_start": zenoh_matching_at_start,
        "zenoh_matching_ever": zenoh_matching_ever,
        "gid": gid.hex(), "zid": str(session.zid()),
        "node": node_fqn(node.namespace, node.name) if not args.no_tokens else None,
        "liveliness_token": token if not args.no_tokens else None,
    }
    if args.v_step:
        report["sends"] = sends
    publisher.undeclare()
    node.undeclare()
    graph.close()
    session.close()
    print_line(report)
    return 0


# ---------------------------------------------------------------------------------------------
# hash-check: rosbags' RIHS01 hashes against the ones seen on the wire

def cmd_hash_check(args) -> int:
    types = RosTypes(args.distro)
    hashes = {t: types.hash(t) for t in sorted(set(KNOWN_TOPICS.values())
                                                | {"geometry_msgs/msg/TwistStamped"})}
    checks = {t: {"rosbags": types.hash(t), "wire": h, "equal": types.hash(t) == h}
              for t, h in WIRE_HASHES.items()}
    ok = all(c["equal"] for c in checks.values())
    print(json.dumps({"distro": args.distro, "hashes": hashes, "wire_checks": checks,
                      "keys": {n: data_keyexpr(args.domain, n, ros_type_to_dds(t), hashes[t])
                               for n, t in KNOWN_TOPICS.items()}}, indent=1))
    print("hash-check: " + ("OK" if ok else "FAILED"), flush=True)
    return 0 if ok else 1


# ---------------------------------------------------------------------------------------------
# selftest: an in-process router, a publisher session and a listener session (clients) on
# 127.0.0.1, without scouting.

def free_tcp_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def cmd_selftest(args) -> int:
    types = RosTypes(args.distro)
    checks = []

    def check(name, ok, detail=""):
        checks.append({"check": name, "ok": bool(ok), "detail": detail})
        print(f"  {'ok  ' if ok else 'FAIL'} {name}{(': ' + str(detail)) if detail else ''}",
              flush=True)

    print("selftest: hashes and CDR")
    for t, h in WIRE_HASHES.items():
        check(f"rosbags RIHS01 of {t} equals the wire's", types.hash(t) == h, types.hash(t))
    tw = types.serialize("geometry_msgs/msg/Twist", twist_plain(0.4, 0.1, True))
    check("Twist CDR starts 00 01 00 00 and is 52 bytes", tw[:4] == b"\x00\x01\x00\x00"
          and len(tw) == 52, tw[:8].hex())
    back = types.deserialize("geometry_msgs/msg/Twist", tw)
    check("Twist round trip (NaN as \"NaN\")", back["linear"]["x"] == "NaN"
          and back["angular"]["z"] == 0.1, json.dumps(back))
    a = unpack_attachment(pack_attachment(7, 123, bytes(range(16))))
    check("attachment 33 bytes round trip", a.get("size") == 33 and a.get("seq") == 7
          and a.get("gid") == bytes(range(16)).hex(), json.dumps(a))
    q = decode_qos("::,10:,:,:,,")
    check("qos '::,10:,:,:,,' = reliable volatile keep_last 10", q["valid"]
          and (q["reliability"], q["durability"], q["history"], q["depth"])
          == ("reliable", "volatile", "keep_last", 10), json.dumps(q))
    check("qos_to_keyexpr(depth=10) == '::,10:,:,:,,'",
          qos_to_keyexpr(depth=10) == "::,10:,:,:,,", qos_to_keyexpr(depth=10))

    print("selftest: round trip through a router on 127.0.0.1")
    port = free_tcp_port()
    ep = f"tcp/127.0.0.1:{port}"
    rargs = argparse.Namespace(**{**vars(args), "listen": [ep], "connect": []})
    router = open_session(rargs, "router")
    cargs = argparse.Namespace(**{**vars(args), "listen": [], "connect": [ep],
                                  "mode": "client"})
    pub_s = open_session(cargs)
    sub_s = open_session(cargs)
    robot = PeerNode(pub_s, args.domain, "balanced")
    pubs = {}
    odom_plain = {"header": {"stamp": {"sec": 1700000000, "nanosec": 5}, "frame_id": "odom"},
                  "child_frame_id": "base_link",
                  "pose": {"pose": {"position": {"x": 1.5, "y": -2.25, "z": 0.0},
                                    "orientation": {"w": 1.0}},
                           "covariance": [float(i) for i in range(36)]},
                  "twist": {"covariance": [float(100 + i) for i in range(36)]}}
    for topic, rostype in [("odom", "nav_msgs/msg/Odometry"),
                           ("cmd_vel", "geometry_msgs/msg/Twist"),
                           ("cmd_vel_stamped", "geometry_msgs/msg/TwistStamped")]:
        dds, h = ros_type_to_dds(rostype), types.hash(rostype)
        robot.endpoint("MP", topic, dds, h, qos_to_keyexpr(depth=10))
        pubs[topic] = (rostype, pub_s.declare_publisher(
            data_keyexpr(args.domain, topic, dds, h), encoding="zenoh/bytes"))
    bogus = pub_s.declare_publisher(data_keyexpr(args.domain, "cmd_vel",
                                                 ros_type_to_dds("geometry_msgs/msg/Twist"),
                                                 BOGUS_HASH))
    gid = secrets.token_bytes(16)
    stamp_ns = time.time_ns()
    state = {"seq": 0, "next": 0.0}

    def tick():
        now = time.monotonic()
        if now < state["next"]:
            return
        state["next"] = now + 0.02
        state["seq"] += 1
        att = pack_attachment(state["seq"], time.time_ns(), gid)
        payloads = {
            "odom": odom_plain,
            "cmd_vel": twist_plain(0.4, 0.1, True),
            "cmd_vel_stamped": {"header": {"stamp": stamp_plain(stamp_ns),
                                           "frame_id": "base_link"},
                                "twist": twist_plain(0.4, 0.1, False)},
        }
        for topic, (rostype, p) in pubs.items():
            p.put(types.serialize(rostype, payloads[topic]), attachment=att)
        bogus.put(types.serialize("geometry_msgs/msg/Twist", twist_plain(9.0, 0, False)),
                  attachment=att)

    specs = [("odom", "odom", "nav_msgs/msg/Odometry"),
             ("cmd_vel", "cmd_vel", "geometry_msgs/msg/Twist"),
             ("cmd_vel_stamped", "cmd_vel_stamped", "geometry_msgs/msg/TwistStamped")]
    largs = argparse.Namespace(**{**vars(cargs), "wildcard": False})
    res = run_listen(types, sub_s, largs, specs, args.seconds, "zenoh_peer_listener", True,
                     on_tick=tick)
    topics = res["topics"]
    for name in ("odom", "cmd_vel", "cmd_vel_stamped"):
        check(f"received {name}", topics[name]["count"] > 0, f"{topics[name]['count']} samples")
    if topics["odom"]["count"]:
        m = topics["odom"]["messages"][0]
        check("odom encapsulation 0001, header 00010000",
              m["encapsulation"] == "0001" and m["encapsulation_header"] == "00010000")
        check("odom pose covariance is 36 values 0..35",
              m.get("data", {}).get("pose", {}).get("covariance") == [float(i) for i in range(36)])
        check("odom attachment decoded (33 bytes, gid)",
              m["attachment"].get("size") == 33 and m["attachment"].get("gid") == gid.hex(),
              json.dumps(m["attachment"]))
    if topics["cmd_vel"]["count"]:
        ms = topics["cmd_vel"]["messages"]
        check("cmd_vel NaN linear.x arrives as NaN", ms[0]["data"]["linear"]["x"] == "NaN")
        check("cmd_vel: nothing from the bogus-hash key",
              all(m["key_matches"] for m in ms), f"{len(ms)} samples")
    if topics["cmd_vel_stamped"]["count"]:
        d = topics["cmd_vel_stamped"]["messages"][0]["data"]
        check("cmd_vel_stamped stamp and frame", d["header"]["stamp"] == stamp_plain(stamp_ns)
              and d["header"]["frame_id"] == "base_link", json.dumps(d["header"]))
    g = res["graph"]
    check("graph shows node /balanced", "/balanced" in g["nodes"], str(g["nodes"]))
    odom_pub = [e for e in g["publishers"] if e["topic"] == "/odom"]
    check("graph: MP /odom with hash_matches true and qos depth 10",
          bool(odom_pub) and odom_pub[0]["hash_matches"] is True
          and odom_pub[0]["qos"]["depth"] == 10,
          odom_pub[0]["key"] if odom_pub else "")
    check("graph: the listener's own MS tokens", len([e for e in g["subscribers"]
                                                      if e["local"]]) == 3)
    robot.undeclare()
    for s in (pub_s, sub_s, router):
        s.close()
    failed = [c for c in checks if not c["ok"]]
    if args.out:
        write_json({"checks": checks, "listen": res}, args.out)
    print(f"selftest: {len(checks) - len(failed)} passed, {len(failed)} failed", flush=True)
    return 1 if failed else 0


# ---------------------------------------------------------------------------------------------
# command line

def main(argv=None) -> int:
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--connect", action="append", default=[], metavar="ENDPOINT",
                        help="Zenoh endpoint to connect to, e.g. tcp/127.0.0.1:7447 "
                             "(repeatable)")
    common.add_argument("--listen", action="append", default=[], metavar="ENDPOINT",
                        help="Zenoh endpoint to listen on (repeatable; default: Zenoh's, or "
                             "none for a peer/client with --no-scouting)")
    common.add_argument("--mode", choices=["peer", "client", "router"], default="peer",
                        help="Zenoh mode (default peer; behind a router without scouting use "
                             "client, see README.md)")
    common.add_argument("--domain", type=int, default=int(os.environ.get("ROS_DOMAIN_ID", "0")),
                        help="ROS domain id (default: $ROS_DOMAIN_ID or 0)")
    common.add_argument("--no-scouting", action="store_true",
                        help="disable multicast and gossip scouting")
    common.add_argument("--no-multicast", action="store_true",
                        help="disable multicast scouting only (gossip stays: peers behind a "
                             "router find each other, as rmw_zenoh's peers do)")
    common.add_argument("--distro", choices=sorted(DISTROS), default="jazzy",
                        help="which ROS 2 message definitions rosbags provides (default jazzy)")
    node_opts = argparse.ArgumentParser(add_help=False)
    node_opts.add_argument("--node-name", default=None,
                           help="ROS node name of this peer's NN token (default zenoh_peer for "
                                "publish, zenoh_peer_listener for listen)")
    node_opts.add_argument("--namespace", default="/", help="its ROS namespace (default /)")
    node_opts.add_argument("--no-tokens", action="store_true",
                           help="declare no liveliness tokens (invisible in the ROS graph)")

    p = argparse.ArgumentParser(prog="zenoh_peer.py", description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="cmd", required=True)

    s = sub.add_parser("router", parents=[common],
                       help="a Zenoh router (a stand-in for rmw_zenohd); prints {\"ready\": true}")
    s.add_argument("--seconds", type=float, default=0.0,
                   help="run this long (default 0: until SIGTERM/SIGINT)")
    s.set_defaults(fn=cmd_router)

    s = sub.add_parser("graph", parents=[common],
                       help="the ROS graph from rmw_zenoh liveliness tokens, as JSON")
    s.add_argument("--seconds", type=float, required=True)
    s.add_argument("--out", default="-", help="JSON file (default stdout)")
    s.set_defaults(fn=cmd_graph)

    s = sub.add_parser("listen", parents=[common, node_opts],
                       help="subscribe to ROS topics for S seconds and write JSON")
    s.add_argument("--seconds", type=float, required=True)
    s.add_argument("--out", required=True, help="JSON file to write ('-' for stdout)")
    s.add_argument("--topics", default=",".join(DEFAULT_LISTEN_TOPICS),
                   help="comma-separated ROS topics; known: " + ", ".join(KNOWN_TOPICS)
                        + "; others as NAME=pkg/msg/Type, or NAME=auto (type from each "
                          "sample's key) (default: %(default)s)")
    s.add_argument("--wildcard", action="store_true",
                   help="subscribe to <domain>/<topic>/*/* instead of the exact key, so that "
                        "samples under another type name or hash arrive too (key_matches "
                        "tells them apart)")
    s.set_defaults(fn=cmd_listen)

    s = sub.add_parser("publish", parents=[common, node_opts],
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
                   help="message k has linear.x = V + k*DV; the report lists every send as "
                        "[CLOCK_REALTIME ns, linear.x] under 'sends'")
    s.add_argument("--malformed", action="store_true",
                   help="send a 5-byte payload (CDR header + 1 byte) that does not decode")
    s.add_argument("--wrong-hash", action="store_true",
                   help=f"publish on the key with the bogus type hash {BOGUS_HASH[:12]}...0")
    s.add_argument("--wait-match", type=float, default=0.0, metavar="S",
                   help="first wait up to S seconds for an MS token of the topic and type "
                        "(the robot's subscriber), then 0.2 s more (default 0)")
    s.set_defaults(fn=cmd_publish)

    s = sub.add_parser("hash-check", parents=[common],
                       help="rosbags' RIHS01 hashes of the known types, checked against the "
                            "wire's for Odometry and Twist")
    s.set_defaults(fn=cmd_hash_check)

    s = sub.add_parser("selftest", parents=[common],
                       help="in-process router + publisher + listener on 127.0.0.1")
    s.add_argument("--seconds", type=float, default=2.0)
    s.add_argument("--out", help="also write the full JSON here")
    s.set_defaults(fn=cmd_selftest)

    args = p.parse_args(argv)
    if getattr(args, "rate", 1.0) <= 0:
        p.error("--rate must be > 0")
    if args.cmd == "selftest":
        args.no_scouting = True
    if args.cmd == "router":
        args.mode = "router"

    def on_signal(_signo, _frame):
        STOP.set()

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    return args.fn(args)


if __name__ == "__main__":
    sys.exit(main())
