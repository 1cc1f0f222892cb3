#!/usr/bin/env python
# -*- coding: utf-8 -*-
"""navcam bridge: runs on Pepper (NAOqi 2.5, Python 2.7; also Python 3) and executes the
authenticated move commands that the navcam agent sends over UDP.

It is the robot side of navcam's command link, written with the standard library only:

* the wire format (postcard varints, raw i8 bytes, enum tags) is decoded and encoded here, and
  the 16-byte truncated HMAC-SHA256 tag is checked with ``hmac``/``hashlib`` in constant time
  (``src/wire/mod.rs`` documents the byte layout; ``tests/data/wire_vectors.json`` holds the
  golden vectors both implementations are tested against);
* ``RobotCore`` applies exactly the rules of the Rust ``RobotLink`` (``src/link/robot.rs``):
  each (session, seq) runs at most once, duplicates get the identical cached Ack, a 256-wide
  replay window per session, a bounded session table with a replay floor (persisted with
  ``--state``), Stop preempts a running move, and a watchdog stops the robot when the moving
  session has been silent for 500 ms;
* ``AlMotionMotor`` drives ALMotion: ``moveTo`` for the turn and then the step (in a worker
  thread, so the watchdog keeps running), ``stopMove`` on Stop or watchdog, external collision
  protection enabled, and ``ALMotion/MoveFailed`` turned into a ``Failed(move_failed)`` Ack.

Each event is written to standard output as one JSON line, in the same format as
``navcam robot-sim``. See ``deploy/pepper/README.md`` for installation and autostart.
"""

from __future__ import division, print_function

import argparse
import binascii
import ctypes
import ctypes.util
import hashlib
import hmac
import json
import math
import os
import socket
import stat
import sys
import threading
import time

# --------------------------------------------------------------------------------------------
# Wire format (mirror of src/wire)
# --------------------------------------------------------------------------------------------

VERSION = 2
TAG_LEN = 16
HEADER_MIN_LEN = 4 + TAG_LEN
# Largest frame: version 1 + session 10 + seq 10 + Ack (tag 1, session 10, seq 10, outcome 1,
# reason 1, range reading: option 1 + seven u16 varints 3 each) = 66, plus the tag.
MAX_DATAGRAM = 66 + TAG_LEN
RECV_BUF = 1536

HEADINGS_DEG = (-30, -20, -10, 0, 10, 20, 30)
MAX_FORWARD_MM = 1000

AGENT_TO_ROBOT = "agent_to_robot"
ROBOT_TO_AGENT = "robot_to_agent"
BODY_KINDS = ("move", "stop", "heartbeat", "ack", "status")
BODY_DIRECTION = {
    "move": AGENT_TO_ROBOT,
    "stop": AGENT_TO_ROBOT,
    "heartbeat": AGENT_TO_ROBOT,
    "ack": ROBOT_TO_AGENT,
    "status": ROBOT_TO_AGENT,
}
OUTCOMES = ("done", "refused", "failed")
REFUSE_REASONS = ("busy", "superseded", "out_of_range", "not_ready")
FAIL_REASONS = ("watchdog", "preempted", "move_failed", "internal")
STATES = ("idle", "moving")
REJECT_REASONS = (
    "oversized",
    "truncated",
    "wrong_version",
    "malformed",
    "trailing_bytes",
    "wrong_direction",
    "bad_mac",
    "out_of_range",
    "replay",
    "stale",
    "stale_session",
)

LABELS = {
    AGENT_TO_ROBOT: b"navcam wire v1 agent->robot",
    ROBOT_TO_AGENT: b"navcam wire v1 robot->agent",
}


class WireError(Exception):
    """A rejected datagram. ``reason`` is one of REJECT_REASONS; an authenticated but
    out-of-range command also carries its session and seq so it can be refused by number."""

    def __init__(self, reason, detail, session=None, seq=None):
        Exception.__init__(self, "%s: %s" % (reason, detail))
        self.reason = reason
        self.detail = detail
        self.session = session
        self.seq = seq


class _Truncated(Exception):
    pass


class LinkKeys(object):
    """The per-direction MAC keys derived from the 32-byte master key."""

    def __init__(self, master):
        master = bytes(master)
        self._keys = dict(
            (d, hmac.new(master, label, hashlib.sha256).digest()) for d, label in LABELS.items()
        )

    def tag(self, direction, frame):
        return hmac.new(self._keys[direction], bytes(frame), hashlib.sha256).digest()[:TAG_LEN]

    def verify(self, direction, frame, tag):
        return len(tag) == TAG_LEN and hmac.compare_digest(self.tag(direction, frame), bytes(tag))


def put_varint(out, value):
    """Appends ``value`` (non-negative) as a LEB128 varint, as postcard writes u16/u32/u64."""
    while True:
        byte = value & 0x7F
        value >>= 7
        if value:
            out.append(byte | 0x80)
        else:
            out.append(byte)
            return


class _Reader(object):
    """Reads postcard fields from a bytearray, as postcard's deserializer does."""

    def __init__(self, data):
        self.data = data
        self.pos = 0
        self.canonical = True

    def byte(self):
        if self.pos >= len(self.data):
            raise _Truncated()
        b = self.data[self.pos]
        self.pos += 1
        return b

    def varint(self, bits):
        max_bytes = (bits + 6) // 7
        # Bits the last possible byte may carry.
        last_max = (1 << (bits - 7 * (max_bytes - 1))) - 1
        value = 0
        for i in range(max_bytes):
            b = self.byte()
            value |= (b & 0x7F) << (7 * i)
            if not b & 0x80:
                if i == max_bytes - 1 and b > last_max:
                    raise WireError("malformed", "varint too long for its field")
                if i > 0 and b == 0:
                    # Over-long: postcard would accept it, navcam's canonical check does not.
                    self.canonical = False
                return value
        raise WireError("malformed", "varint too long for its field")

    def i8(self):
        b = self.byte()
        return b - 256 if b >= 128 else b

    def tag(self, names):
        i = self.varint(32)
        if i >= len(names):
            raise WireError("malformed", "unknown body, outcome, reason or state tag")
        return names[i]


def _check_ranges(body):
    """(field, value) of the first out-of-range field, or None (MoveCmd::validate's rules)."""
    if body["kind"] == "move":
        if body["turn_deg"] not in HEADINGS_DEG:
            return ("turn_deg", body["turn_deg"])
        if body["forward_mm"] > MAX_FORWARD_MM:
            return ("forward_mm", body["forward_mm"])
    return None


def encode_frame(session, seq, body):
    """The postcard bytes of a frame (everything before the tag)."""
    out = bytearray([VERSION])
    put_varint(out, session)
    put_varint(out, seq)
    kind = body["kind"]
    put_varint(out, BODY_KINDS.index(kind))
    if kind == "move":
        out.append(body["turn_deg"] & 0xFF)
        put_varint(out, body["forward_mm"])
    elif kind == "ack":
        put_varint(out, body["session"])
        put_varint(out, body["seq"])
        put_varint(out, OUTCOMES.index(body["outcome"]))
        if body["outcome"] == "refused":
            put_varint(out, REFUSE_REASONS.index(body["reason"]))
        elif body["outcome"] == "failed":
            put_varint(out, FAIL_REASONS.index(body["reason"]))
        front = body.get("front_mm")
        if front is None:
            out.append(0)
        else:
            out.append(1)
            for mm in front:
                put_varint(out, mm)
    elif kind == "status":
        put_varint(out, STATES.index(body["state"]))
        for field in ("session", "seq", "executed", "rejected", "watchdog_stops"):
            put_varint(out, body[field])
    return out


def encode(keys, session, seq, body):
    """A complete datagram: frame plus the tag of the body's direction."""
    if _check_ranges(body) is not None:
        raise ValueError("out of range: %r" % (_check_ranges(body),))
    frame = encode_frame(session, seq, body)
    return bytes(frame + bytearray(keys.tag(BODY_DIRECTION[body["kind"]], frame)))


def _parse_body(r):
    kind = r.tag(BODY_KINDS)
    body = {"kind": kind}
    if kind == "move":
        body["turn_deg"] = r.i8()
        body["forward_mm"] = r.varint(16)
    elif kind == "ack":
        body["session"] = r.varint(64)
        body["seq"] = r.varint(64)
        body["outcome"] = r.tag(OUTCOMES)
        body["reason"] = None
        if body["outcome"] == "refused":
            body["reason"] = r.tag(REFUSE_REASONS)
        elif body["outcome"] == "failed":
            body["reason"] = r.tag(FAIL_REASONS)
        present = r.byte()
        if present == 0:
            body["front_mm"] = None
        elif present == 1:
            body["front_mm"] = [r.varint(16) for _ in HEADINGS_DEG]
        else:
            raise WireError("malformed", "range reading neither absent nor present")
    elif kind == "status":
        body["state"] = r.tag(STATES)
        body["session"] = r.varint(64)
        body["seq"] = r.varint(64)
        body["executed"] = r.varint(32)
        body["rejected"] = r.varint(32)
        body["watchdog_stops"] = r.varint(32)
    return body


def decode(keys, direction, data):
    """Decodes and authenticates a datagram travelling in ``direction``; returns
    ``(session, seq, body)`` or raises WireError, checking in the same order as the Rust
    decoder so both give the same reason."""
    data = bytearray(data)
    n = len(data)
    if n > MAX_DATAGRAM:
        raise WireError("oversized", "%d bytes" % n)
    if n < HEADER_MIN_LEN:
        if n and data[0] != VERSION:
            raise WireError("wrong_version", "version %d" % data[0])
        raise WireError("truncated", "%d bytes" % n)
    if data[0] != VERSION:
        raise WireError("wrong_version", "version %d" % data[0])
    r = _Reader(data)
    try:
        r.byte()
        session = r.varint(64)
        seq = r.varint(64)
        body = _parse_body(r)
    except _Truncated:
        raise WireError("truncated", "%d bytes" % n)
    if not r.canonical:
        raise WireError("malformed", "non-canonical encoding (over-long varint)")
    frame, rest = data[: r.pos], data[r.pos :]
    if len(rest) < TAG_LEN:
        raise WireError("truncated", "%d bytes" % n)
    if len(rest) > TAG_LEN:
        raise WireError("trailing_bytes", "%d extra bytes" % (len(rest) - TAG_LEN))
    if BODY_DIRECTION[body["kind"]] != direction:
        raise WireError("wrong_direction", "a %s body does not travel %s" % (body["kind"], direction))
    if not keys.verify(direction, frame, rest):
        raise WireError("bad_mac", "bad MAC")
    bad = _check_ranges(body)
    if bad is not None:
        raise WireError("out_of_range", "%s = %s" % bad, session, seq)
    return session, seq, body


# --------------------------------------------------------------------------------------------
# Keys and state files
# --------------------------------------------------------------------------------------------


class KeyFileError(Exception):
    pass


def load_key(path):
    """Reads a key file made by ``navcam keygen``: 64 hex digits, mode 600."""
    try:
        st = os.stat(path)
    except OSError as e:
        raise KeyFileError("cannot read key file %s: %s" % (path, e))
    mode = stat.S_IMODE(st.st_mode)
    if mode & 0o077:
        raise KeyFileError(
            "key file %s is accessible by group or others (mode %04o); restrict it with "
            "`chmod 600 %s`" % (path, mode, path)
        )
    with open(path, "rb") as f:
        text = f.read(1025).strip()
    try:
        key = bytearray(binascii.unhexlify(text))
    except (TypeError, ValueError, binascii.Error):
        key = None
    if key is None or len(key) != 32:
        raise KeyFileError("key file %s is not a navcam key (expected 64 hex digits)" % path)
    return bytes(key)


def load_floor(path):
    try:
        with open(path) as f:
            text = f.read()
    except IOError as e:
        if getattr(e, "errno", None) == 2:
            return None
        raise
    try:
        return int(text.strip())
    except ValueError:
        raise ValueError(
            "state file %s does not hold a sequence number; delete it to reset the replay floor"
            % path
        )


def store_floor(path, floor):
    tmp = path + ".tmp"
    with open(tmp, "w") as f:
        f.write("%d\n" % floor)
    os.rename(tmp, path)


def wallclock_us():
    return int(time.time() * 1e6)


class _Timespec(ctypes.Structure):
    _fields_ = [("tv_sec", ctypes.c_long), ("tv_nsec", ctypes.c_long)]


def _make_monotonic():
    if hasattr(time, "monotonic"):
        return time.monotonic
    # Python 2.7 (NAOqi 2.5): CLOCK_MONOTONIC through libc, so a wall-clock change cannot
    # delay the watchdog.
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        ts = _Timespec()

        def monotonic():
            if libc.clock_gettime(1, ctypes.byref(ts)) != 0:
                return time.time()
            return ts.tv_sec + ts.tv_nsec * 1e-9

        monotonic()
        return monotonic
    except (OSError, AttributeError):
        return time.time


monotonic = _make_monotonic()


# --------------------------------------------------------------------------------------------
# The robot side (mirror of src/link/robot.rs)
# --------------------------------------------------------------------------------------------

WINDOW = 256
ACK_CACHE = 4


class ReplayWindow(object):
    def __init__(self):
        self.highest = None
        self.bits = 0

    def accept(self, seq):
        """None if accepted (and recorded), else "replay" or "stale"."""
        if self.highest is None:
            self.highest, self.bits = seq, 1
            return None
        if seq > self.highest:
            shift = seq - self.highest
            self.bits = ((self.bits << shift) | 1) & ((1 << WINDOW) - 1) if shift < WINDOW else 1
            self.highest = seq
            return None
        back = self.highest - seq
        if back >= WINDOW:
            return "stale"
        if self.bits >> back & 1:
            return "replay"
        self.bits |= 1 << back
        return None


class _Session(object):
    def __init__(self, sid, addr, now):
        self.id = sid
        self.addr = addr
        self.window = ReplayWindow()
        self.last_heard = now
        self.last_cmd_seq = None
        self.acks = []  # [(seq, datagram)], newest last, at most ACK_CACHE

    def cached(self, seq):
        for s, d in self.acks:
            if s == seq:
                return d
        return None

    def cache(self, seq, datagram):
        self.acks.append((seq, datagram))
        del self.acks[:-ACK_CACHE]


def _hex16(v):
    return "%016x" % v


class RobotCore(object):
    """The robot side of the link as a state machine: ``handle`` and ``poll`` take the time in
    microseconds and return ``(replies, events)``, replies being ``(addr, bytes)`` pairs and
    events dicts in robot-sim's JSON format. Motion goes to ``motor`` (see AlMotionMotor)."""

    def __init__(self, keys, motor, robot_id, first_seq, floor, watchdog_us=500000, max_sessions=256):
        self.keys = keys
        self.motor = motor
        self.id = robot_id
        self.next_seq = first_seq
        self.floor = floor
        self.high_water = floor
        self.watchdog_us = watchdog_us
        self.max_sessions = max(1, max_sessions)
        self.sessions = {}
        self.motion = None  # dict(session, seq, addr, last_heard)
        self.last_motion_cmd = (0, 0)
        self.counters = dict(
            moves_started=0, moves_done=0, moves_failed=0, stops_command=0, stops_watchdog=0,
            refused=0, duplicates=0, heartbeats=0, sessions_admitted=0, sessions_evicted=0,
        )
        self.rejected = dict((r, 0) for r in REJECT_REASONS)

    # -- helpers ---------------------------------------------------------------------------

    def _make(self, body):
        d = encode(self.keys, self.id, self.next_seq, body)
        self.next_seq += 1
        return d

    def _status(self):
        if self.motion is not None:
            state, (s, q) = "moving", (self.motion["session"], self.motion["seq"])
        else:
            state, (s, q) = "idle", self.last_motion_cmd
        c = self.counters
        return self._make({
            "kind": "status", "state": state, "session": s, "seq": q,
            # u32 on the wire; saturate as the Rust side does.
            "executed": min(c["moves_started"] + c["stops_command"], 0xFFFFFFFF),
            "rejected": min(sum(self.rejected.values()), 0xFFFFFFFF),
            "watchdog_stops": min(c["stops_watchdog"], 0xFFFFFFFF),
        })

    def _ack(self, to, session, seq, outcome, reason, replies):
        # Where the robot now stands still: what its front laser sees from there (none for a
        # refusal, which may come while another move runs).
        front = None
        if outcome != "refused":
            front = getattr(self.motor, "front_range_mm", lambda: None)()
        d = self._make({"kind": "ack", "session": session, "seq": seq, "outcome": outcome,
                        "reason": reason, "front_mm": front})
        entry = self.sessions.get(session)
        if entry is not None:
            entry.cache(seq, d)
        replies.append((to, d))

    def _finish(self, m, outcome, reason, replies):
        entry = self.sessions.get(m["session"])
        to = entry.addr if entry is not None else m["addr"]
        self._ack(to, m["session"], m["seq"], outcome, reason, replies)

    def _reject(self, reason, length, events, session=None, seq=None):
        self.rejected[reason] += 1
        events.append({"kind": "reject", "reason": reason, "len": length,
                       "session": _hex16(session) if session is not None else None, "seq": seq})

    def _refuse(self, to, session, seq, reason, replies, events):
        self.counters["refused"] += 1
        self._ack(to, session, seq, "refused", reason, replies)
        events.append({"kind": "refused", "reason": reason, "session": _hex16(session), "seq": seq})

    def _admit(self, now, addr, session, events):
        evicted = None
        if len(self.sessions) >= self.max_sessions:
            old = min(self.sessions.values(), key=lambda s: s.last_heard)
            if old.window.highest is not None:
                self.floor = max(self.floor, old.window.highest)
            evicted = old.id
            del self.sessions[old.id]
            self.counters["sessions_evicted"] += 1
        self.sessions[session] = _Session(session, addr, now)
        self.counters["sessions_admitted"] += 1
        events.append({"kind": "session", "session": _hex16(session),
                       "evicted": _hex16(evicted) if evicted is not None else None})
        return self.sessions[session]

    def next_wakeup_us(self):
        if self.motion is None:
            return None
        return self.motion["last_heard"] + self.watchdog_us

    # -- the two entry points --------------------------------------------------------------

    def handle(self, now, addr, data):
        replies, events = [], []
        try:
            session, seq, body = decode(self.keys, AGENT_TO_ROBOT, data)
            cmd = body
        except WireError as e:
            if e.reason != "out_of_range":
                self._reject(e.reason, len(data), events)
                return replies, events
            self._reject("out_of_range", len(data), events, e.session, e.seq)
            session, seq, cmd = e.session, e.seq, {"kind": "invalid"}
        self._authentic(now, addr, session, seq, cmd, len(data), replies, events)
        return replies, events

    def poll(self, now):
        replies, events = [], []
        m = self.motion
        if m is None:
            return replies, events
        state, result = self.motor.poll(now)
        if state == "running":
            silent = now - m["last_heard"]
            if silent >= self.watchdog_us:
                self.motor.stop(now)
                self.motion = None
                self.counters["stops_watchdog"] += 1
                self.counters["moves_failed"] += 1
                self._finish(m, "failed", "watchdog", replies)
                events.append({"kind": "stop", "reason": "watchdog", "session": _hex16(m["session"]),
                               "seq": m["seq"], "preempted_session": None, "preempted_seq": None,
                               "silent_ms": silent / 1e3})
        else:
            # "finished" (result None = done, else a fail reason) or "idle" (lost track).
            if state != "finished":
                result = "internal"
            self.motion = None
            if result is None:
                self.counters["moves_done"] += 1
                outcome = "done"
            else:
                self.counters["moves_failed"] += 1
                outcome = "failed"
            self._finish(m, outcome, result, replies)
            events.append({"kind": outcome, "reason": result, "session": _hex16(m["session"]),
                           "seq": m["seq"]})
        return replies, events

    def _authentic(self, now, addr, session, seq, cmd, length, replies, events):
        kind = cmd["kind"]
        is_command = kind != "heartbeat"
        entry = self.sessions.get(session)
        if entry is None:
            if seq <= self.floor:
                self._reject("stale_session", length, events, session, seq)
                return
            entry = self._admit(now, addr, session, events)

        # 1. Duplicates of handled commands get the same answer again.
        if is_command:
            d = entry.cached(seq)
            if d is not None:
                self.counters["duplicates"] += 1
                replies.append((addr, d))
                events.append({"kind": "duplicate", "session": _hex16(session), "seq": seq})
                return
            m = self.motion
            if m is not None and m["session"] == session and m["seq"] == seq:
                self.counters["duplicates"] += 1
                replies.append((addr, self._status()))
                events.append({"kind": "duplicate", "session": _hex16(session), "seq": seq})
                return

        # 2. The replay window.
        why = entry.window.accept(seq)
        if why is not None:
            self._reject(why, length, events, session, seq)
            return
        entry.last_heard = now
        entry.addr = addr
        self.high_water = max(self.high_water, seq)
        if self.motion is not None and self.motion["session"] == session:
            self.motion["last_heard"] = now
            self.motion["addr"] = addr

        if not is_command:
            self.counters["heartbeats"] += 1
            replies.append((addr, self._status()))
            return

        # 3. A command older than the session's last one must not run after it.
        if entry.last_cmd_seq is not None and seq < entry.last_cmd_seq:
            self._refuse(addr, session, seq, "superseded", replies, events)
            return
        entry.last_cmd_seq = seq

        if kind == "invalid":
            self._refuse(addr, session, seq, "out_of_range", replies, events)
        elif kind == "stop":
            pre = self.motion
            self.motion = None
            self.motor.stop(now)
            self.counters["stops_command"] += 1
            self.last_motion_cmd = (session, seq)
            if pre is not None:
                self.counters["moves_failed"] += 1
                self._finish(pre, "failed", "preempted", replies)
            self._ack(addr, session, seq, "done", None, replies)
            events.append({
                "kind": "stop", "reason": "command", "session": _hex16(session), "seq": seq,
                "preempted_session": _hex16(pre["session"]) if pre else None,
                "preempted_seq": pre["seq"] if pre else None, "silent_ms": None,
            })
        elif kind == "move":
            if self.motion is not None:
                self._refuse(addr, session, seq, "busy", replies, events)
                return
            refusal = self.motor.start(now, cmd["turn_deg"], cmd["forward_mm"])
            if refusal is not None:
                self._refuse(addr, session, seq, refusal, replies, events)
                return
            self.motion = {"session": session, "seq": seq, "addr": addr, "last_heard": now}
            self.last_motion_cmd = (session, seq)
            self.counters["moves_started"] += 1
            events.append({
                "kind": "move", "session": _hex16(session), "seq": seq,
                "turn_deg": cmd["turn_deg"], "forward_mm": cmd["forward_mm"],
                "duration_ms": pepper_duration_s(cmd["turn_deg"], cmd["forward_mm"]) * 1e3,
            })
            replies.append((addr, self._status()))


# Pepper's default speeds under ALMotion.moveTo (src/nav.rs).
PEPPER_WALK_SPEED_MPS = 0.35
PEPPER_TURN_SPEED_RADPS = 1.0


def pepper_duration_s(turn_deg, forward_mm):
    return abs(math.radians(turn_deg)) / PEPPER_TURN_SPEED_RADPS + forward_mm / 1000.0 / PEPPER_WALK_SPEED_MPS


# --------------------------------------------------------------------------------------------
# The front range reading (mirror of src/range.rs)
# --------------------------------------------------------------------------------------------

# Pepper's front horizontal laser: 15 segments, each an (X, Y) point in the laser's frame, in
# metres. The laser sits FRONT_LASER_X_M ahead of the base's centre (the offset ROS's
# naoqi_driver adds; check it on your robot with a box at a measured distance).
FRONT_LASER_KEYS = [
    "Device/SubDeviceList/Platform/LaserSensor/Front/Horizontal/Seg%02d/%s/Sensor/Value" % (i, axis)
    for i in range(1, 16) for axis in ("X", "Y")
]
FRONT_LASER_X_M = 0.056
# Segments nearer than this to the laser are taken as no echo (a laser that is off reads 0).
FRONT_LASER_MIN_M = 0.02
# The farthest reading navcam's decider uses: the laser's origin plus its 1.5 m range
# (navcam::range::Fan::PEPPER.max_reading_m()); it means "nothing hit in this corridor".
FRONT_REACH_MM = 1556
CORRIDOR_HALF_M = 0.30


def front_reading_mm(points):
    """navcam's free space from hit points ``(x, y)`` in the base frame (metres, x ahead, y
    left): per heading of HEADINGS_DEG, the distance along it to the nearest point inside its
    0.6 m-wide corridor, in mm, capped at FRONT_REACH_MM."""
    out = [FRONT_REACH_MM] * len(HEADINGS_DEG)
    for x, y in points:
        for k, deg in enumerate(HEADINGS_DEG):
            a = math.radians(deg)
            along = x * math.cos(a) + y * math.sin(a)
            lateral = -x * math.sin(a) + y * math.cos(a)
            if along > 0 and abs(lateral) <= CORRIDOR_HALF_M:
                out[k] = min(out[k], int(along * 1000))
    return out


# --------------------------------------------------------------------------------------------
# Motors
# --------------------------------------------------------------------------------------------


class AlMotionMotor(object):
    """Drives Pepper's base through ALMotion (a qi service object, or anything with the same
    methods). Moves run in a worker thread: turn with ``moveTo(0, 0, theta)``, then walk with
    ``moveTo(x, 0, 0)``; ``stopMove`` ends them. ``ALMotion/MoveFailed`` (an obstacle, the
    collision protection) during a move, or ``moveTo`` returning False, fails the move."""

    def __init__(self, motion, memory, log=None):
        self.motion = motion
        self.memory = memory
        self.log = log or (lambda msg: None)
        self._lock = threading.Lock()
        self._generation = 0
        self._running = False
        self._result = None  # ("finished", reason-or-None) waiting to be polled
        self._failed = False
        # Keep the external collision protection on: Pepper then refuses to drive into what its
        # sensors see, and reports it with ALMotion/MoveFailed.
        self.motion.setExternalCollisionProtectionEnabled("All", True)
        self._subscriber = memory.subscriber("ALMotion/MoveFailed")
        self._subscriber.signal.connect(self._on_move_failed)

    def front_range_mm(self):
        """The front laser's reading now (``front_reading_mm``), or None if ALMemory does not
        have it (a robot without the laser, a NAOqi that does not publish it)."""
        try:
            v = self.memory.getListData(FRONT_LASER_KEYS)
            # A segment at the laser itself (0, 0) is no echo, not an obstacle: dropped.
            points = [
                (float(v[i]) + FRONT_LASER_X_M, float(v[i + 1]))
                for i in range(0, len(FRONT_LASER_KEYS), 2)
                if v[i] is not None and v[i + 1] is not None
                and math.hypot(float(v[i]), float(v[i + 1])) >= FRONT_LASER_MIN_M
            ]
        except Exception as e:
            self.log("front laser not readable: %s" % e)
            return None
        if not points:
            return None
        return front_reading_mm(points)

    def _on_move_failed(self, value):
        self.log("ALMotion/MoveFailed: %r" % (value,))
        with self._lock:
            if self._running:
                self._failed = True

    def _ready(self):
        try:
            if not self.motion.getExternalCollisionProtectionEnabled("All"):
                self.motion.setExternalCollisionProtectionEnabled("All", True)
                if not self.motion.getExternalCollisionProtectionEnabled("All"):
                    self.log("external collision protection is off and cannot be enabled")
                    return False
            if not self.motion.robotIsWakeUp():
                self.log("robot is not awake (ALMotion.wakeUp); refusing moves")
                return False
        except Exception as e:  # a NAOqi error: do not move
            self.log("ALMotion not ready: %s" % e)
            return False
        return True

    def start(self, now, turn_deg, forward_mm):
        if not self._ready():
            return "not_ready"
        with self._lock:
            self._generation += 1
            gen = self._generation
            self._running = True
            self._failed = False
            self._result = None
        t = threading.Thread(target=self._run, args=(gen, turn_deg, forward_mm))
        t.daemon = True
        t.start()
        return None

    def _current(self, gen):
        with self._lock:
            return gen == self._generation and self._running

    def _run(self, gen, turn_deg, forward_mm):
        reason = None
        try:
            steps = []
            if turn_deg:
                steps.append((0.0, 0.0, math.radians(turn_deg)))
            if forward_mm:
                steps.append((forward_mm / 1000.0, 0.0, 0.0))
            for x, y, theta in steps:
                if not self._current(gen):
                    return
                ok = self.motion.moveTo(x, y, theta)
                with self._lock:
                    failed = self._failed
                if failed or ok is False:
                    reason = "move_failed"
                    break
        except Exception as e:
            self.log("moveTo raised: %s" % e)
            reason = "internal"
        with self._lock:
            if gen == self._generation and self._running:
                self._running = False
                self._result = ("finished", reason)

    def stop(self, now):
        with self._lock:
            self._generation += 1
            self._running = False
            self._result = None
        try:
            self.motion.stopMove()
        except Exception as e:
            self.log("stopMove raised: %s" % e)

    def poll(self, now):
        with self._lock:
            if self._result is not None:
                r, self._result = self._result, None
                return r
            return ("running", None) if self._running else ("idle", None)


class TimerMotor(object):
    """A motor that only waits as long as Pepper would (``--simulate``, for trying the bridge
    on a desktop without NAOqi)."""

    def __init__(self, speed_factor=1.0):
        self.speed_factor = speed_factor
        self.end = None

    def start(self, now, turn_deg, forward_mm):
        self.end = now + int(pepper_duration_s(turn_deg, forward_mm) * 1e6 / self.speed_factor)
        return None

    def stop(self, now):
        self.end = None

    def poll(self, now):
        if self.end is None:
            return ("idle", None)
        if now >= self.end:
            self.end = None
            return ("finished", None)
        return ("running", None)


# --------------------------------------------------------------------------------------------
# The server loop
# --------------------------------------------------------------------------------------------


class Bridge(object):
    """RobotCore on a UDP socket. ``serve_forever`` runs until ``shutdown`` is called."""

    POLL_S = 0.02  # ALMotion has no "move ends at" hint: look at it every 20 ms.

    def __init__(self, core, sock, out=None, state_path=None, clock=None):
        self.core = core
        self.sock = sock
        self.out = out if out is not None else sys.stdout
        self.state_path = state_path
        self.stored_floor = core.high_water
        self.clock = clock or (lambda: int(monotonic() * 1e6))
        self.t0 = self.clock()
        self._stop = threading.Event()
        self.events = []  # every event, for tests and diagnostics (bounded)

    def shutdown(self):
        self._stop.set()

    def _emit(self, now, replies, events):
        for addr, d in replies:
            try:
                self.sock.sendto(d, addr)
            except socket.error:
                pass  # a lost datagram; the agent retransmits
        for e in events:
            e = dict(e)
            e["t_ms"] = (now - self.t0) / 1e3
            self.events.append(e)
            del self.events[:-10000]
            self.out.write(json.dumps(e, sort_keys=True) + "\n")
            self.out.flush()
            if (self.state_path and e["kind"] in ("move", "stop", "refused")
                    and self.core.high_water > self.stored_floor):
                store_floor(self.state_path, self.core.high_water)
                self.stored_floor = self.core.high_water

    def serve_forever(self):
        while not self._stop.is_set():
            now = self.clock()
            self._emit(now, *self.core.poll(now))
            wait = self.POLL_S
            wake = self.core.next_wakeup_us()
            if wake is not None:
                wait = min(wait, max(0.0, (wake - now) / 1e6))
            self.sock.settimeout(max(wait, 0.0005))
            try:
                data, addr = self.sock.recvfrom(RECV_BUF)
            except socket.timeout:
                continue
            except socket.error:
                continue
            now = self.clock()
            self._emit(now, *self.core.poll(now))
            self._emit(now, *self.core.handle(now, addr, data))


def _connect_naoqi(url):
    import qi  # available on the robot (NAOqi 2.5)

    session = qi.Session()
    session.connect(url)
    return session.service("ALMotion"), session.service("ALMemory"), session


def main(argv=None):
    p = argparse.ArgumentParser(description="navcam bridge: authenticated UDP commands to ALMotion")
    p.add_argument("--listen", default="0.0.0.0:5605", help="HOST:PORT to listen on")
    p.add_argument("--key", required=True, help="key file from `navcam keygen` (mode 600)")
    p.add_argument("--naoqi", default="tcp://127.0.0.1:9559", help="NAOqi URL")
    p.add_argument("--watchdog-ms", type=int, default=500)
    p.add_argument("--sessions", type=int, default=256)
    p.add_argument("--state", help="persist the replay floor in this file")
    p.add_argument("--clock-skew-ms", type=int, default=5000)
    p.add_argument("--no-clock-floor", action="store_true")
    p.add_argument("--simulate", action="store_true", help="no NAOqi: moves are timers")
    p.add_argument("--speed-factor", type=float, default=1.0, help="with --simulate")
    a = p.parse_args(argv)

    def log(msg):
        sys.stderr.write("navcam_bridge: %s\n" % msg)
        sys.stderr.flush()

    try:
        keys = LinkKeys(load_key(a.key))
    except KeyFileError as e:
        log("error: %s" % e)
        return 1
    persisted = load_floor(a.state) if a.state else None
    clock_floor = None
    if not a.no_clock_floor and not a.state:
        clock_floor = max(0, wallclock_us() - a.clock_skew_ms * 1000)
    floor = max(persisted or 0, clock_floor or 0)

    if a.simulate:
        motor = TimerMotor(a.speed_factor)
    else:
        motion, memory, _session = _connect_naoqi(a.naoqi)
        motor = AlMotionMotor(motion, memory, log)

    host, port = a.listen.rsplit(":", 1)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind((host, int(port)))
    robot_id = int(binascii.hexlify(os.urandom(8)), 16) or 1
    core = RobotCore(keys, motor, robot_id, wallclock_us(), floor,
                     watchdog_us=a.watchdog_ms * 1000, max_sessions=a.sessions)
    bridge = Bridge(core, sock, state_path=a.state)
    sys.stdout.write(json.dumps({"kind": "listening", "t_ms": 0.0,
                                 "addr": "%s:%d" % sock.getsockname(), "floor": floor,
                                 "watchdog_ms": a.watchdog_ms}, sort_keys=True) + "\n")
    sys.stdout.flush()
    try:
        bridge.serve_forever()
    except KeyboardInterrupt:
        pass
    finally:
        motor.stop(0)
    return 0


if __name__ == "__main__":
    sys.exit(main())
