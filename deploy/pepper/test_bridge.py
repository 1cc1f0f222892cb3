#!/usr/bin/env python
# -*- coding: utf-8 -*-
"""Tests of the Pepper bridge (deploy/pepper/navcam_bridge.py) with a fake ALMotion.

* every golden vector in tests/data/wire_vectors.json decodes to its fields and encodes back
  to its bytes, and every invalid vector is rejected for its reason;
* the robot-side rules (at-most-once, cached Acks, replay window, session floor, watchdog,
  Stop preemption) under hand-driven time;
* the ALMotion adapter: turn then walk with moveTo, collision protection on, stopMove,
  ALMotion/MoveFailed -> Failed(move_failed);
* live loopback: the Rust `navcam send` (NAVCAM_BIN, default target/debug/navcam) drives the
  bridge over UDP, including a killed sender stopped by the watchdog.

Run: python3 deploy/pepper/test_bridge.py  (also runs under Python 2.7)
"""

from __future__ import division, print_function

import binascii
import json
import math
import os
import random
import shutil
import socket
import subprocess
import sys
import tempfile
import threading
import time
import unittest

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
sys.path.insert(0, HERE)

import navcam_bridge as nb  # noqa: E402

VECTORS = os.path.join(ROOT, "tests", "data", "wire_vectors.json")
MS = 1000


def unhex(s):
    return binascii.unhexlify(s.encode("ascii"))


def vector_body(b):
    """A vector's body with sessions as integers (the decoder's form)."""
    b = dict(b)
    if "session" in b:
        b["session"] = int(b["session"], 16)
    return b


class GoldenVectors(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        with open(VECTORS) as f:
            cls.v = json.load(f)
        cls.keys = nb.LinkKeys(unhex(cls.v["key_hex"]))

    def test_constants_match_the_rust_side(self):
        self.assertEqual(self.v["max_datagram"], nb.MAX_DATAGRAM)
        self.assertEqual(self.v["tag_len"], nb.TAG_LEN)
        self.assertEqual(self.v["version"], nb.VERSION)
        self.assertEqual(self.v["front_range"]["reach_mm"], nb.FRONT_REACH_MM)

    def test_the_front_laser_reading_matches_the_rust_side(self):
        for case in self.v["front_range"]["readings"]:
            got = nb.front_reading_mm([tuple(h) for h in case["hits"]])
            # Rust rounds in f32, the bridge in double precision: within a millimetre.
            self.assertTrue(all(abs(a - b) <= 1 for a, b in zip(got, case["reading_mm"])),
                            (case, got))
            self.assertEqual(len(got), 7)

    def test_every_valid_vector_decodes_and_encodes_back(self):
        kinds = set()
        for vec in self.v["valid"]:
            data = unhex(vec["hex"])
            session, seq, body = nb.decode(self.keys, vec["direction"], data)
            self.assertEqual(session, int(vec["session"], 16), vec["name"])
            self.assertEqual(seq, vec["seq"], vec["name"])
            self.assertEqual(body, vector_body(vec["body"]), vec["name"])
            again = nb.encode(self.keys, session, seq, vector_body(vec["body"]))
            self.assertEqual(binascii.hexlify(again).decode(), vec["hex"], vec["name"])
            kinds.add(body["kind"])
        self.assertEqual(kinds, set(nb.BODY_KINDS))

    def test_every_invalid_vector_is_rejected_for_its_reason(self):
        self.assertTrue(len(self.v["invalid"]) >= 10)
        for vec in self.v["invalid"]:
            with self.assertRaises(nb.WireError) as cm:
                nb.decode(self.keys, vec["direction"], unhex(vec["hex"]))
            self.assertEqual(cm.exception.reason, vec["reason"], vec["name"])

    def test_any_single_byte_change_is_rejected(self):
        rng = random.Random(5)
        for vec in self.v["valid"]:
            data = bytearray(unhex(vec["hex"]))
            for _ in range(50):
                bad = bytearray(data)
                i = rng.randrange(len(bad))
                bad[i] ^= 1 << rng.randrange(8)
                with self.assertRaises(nb.WireError):
                    nb.decode(self.keys, vec["direction"], bytes(bad))


class KeyFiles(unittest.TestCase):
    def setUp(self):
        self.dir = tempfile.mkdtemp()
        self.path = os.path.join(self.dir, "key")

    def tearDown(self):
        shutil.rmtree(self.dir)

    def test_private_hex_keys_load_and_others_are_refused(self):
        with open(self.path, "w") as f:
            f.write("ab" * 32 + "\n")
        os.chmod(self.path, 0o644)
        with self.assertRaises(nb.KeyFileError) as cm:
            nb.load_key(self.path)
        self.assertIn("chmod 600", str(cm.exception))
        os.chmod(self.path, 0o600)
        self.assertEqual(nb.load_key(self.path), b"\xab" * 32)
        with open(self.path, "w") as f:
            f.write("not a key")
        with self.assertRaises(nb.KeyFileError):
            nb.load_key(self.path)


KEY = bytes(bytearray(range(32)))


def dgram(session, seq, body, key=KEY):
    return nb.encode(nb.LinkKeys(key), session, seq, body)


def move(turn, fwd):
    return {"kind": "move", "turn_deg": turn, "forward_mm": fwd}


def replies_of(replies):
    keys = nb.LinkKeys(KEY)
    return [nb.decode(keys, nb.ROBOT_TO_AGENT, d)[2] for _, d in replies]


class RobotRules(unittest.TestCase):
    """RobotCore under hand-driven time (the same cases as src/link/robot.rs's tests)."""

    def core(self, **kw):
        return nb.RobotCore(nb.LinkKeys(KEY), nb.TimerMotor(kw.pop("speed", 1.0)), 0xABC, 1,
                            kw.pop("floor", 1000), **kw)

    def test_a_move_runs_once_and_duplicates_get_the_identical_ack(self):
        c = self.core()
        m = dgram(7, 5000, move(10, 100))
        r, e = c.handle(0, "a", m)
        self.assertEqual([x["kind"] for x in e], ["session", "move"])
        self.assertEqual(replies_of(r)[0]["state"], "moving")
        r, e = c.handle(10 * MS, "a", m)
        self.assertEqual(e[0]["kind"], "duplicate")
        d = int(nb.pepper_duration_s(10, 100) * 1e6)
        t, seq = 0, 5001
        while t + 100 * MS < d:
            t += 100 * MS
            c.handle(t, "a", dgram(7, seq, {"kind": "heartbeat"}))
            seq += 1
            self.assertEqual(c.poll(t)[0], [])
        r, e = c.poll(d)
        self.assertEqual(replies_of(r), [{"kind": "ack", "session": 7, "seq": 5000,
                                          "outcome": "done", "reason": None,
                                          "front_mm": None}])
        first = r[0][1]
        r, e = c.handle(d + MS, "a", m)
        self.assertEqual(r[0][1], first, "byte-identical Ack for the duplicate")
        self.assertEqual(c.counters["moves_started"], 1)
        self.assertEqual(c.counters["duplicates"], 2)

    def test_acks_of_finished_moves_carry_the_motors_range_reading(self):
        class RangedTimer(nb.TimerMotor):
            def front_range_mm(self):
                return [1556, 1556, 900, 420, 900, 1556, 1556]

        c = nb.RobotCore(nb.LinkKeys(KEY), RangedTimer(), 0xABC, 1, 1000)
        c.handle(0, "a", dgram(7, 5000, move(0, 100)))
        d = int(nb.pepper_duration_s(0, 100) * 1e6)
        c.handle(d // 2, "a", dgram(7, 5001, {"kind": "heartbeat"}))
        r, _ = c.poll(d)
        self.assertEqual(replies_of(r)[0]["front_mm"], [1556, 1556, 900, 420, 900, 1556, 1556])
        # A refusal (here: busy with another move) carries none.
        c.handle(d + MS, "a", dgram(7, 5002, move(0, 500)))
        r, _ = c.handle(d + 2 * MS, "a", dgram(7, 5003, move(0, 500)))
        refusals = [b for b in replies_of(r) if b["kind"] == "ack"]
        self.assertEqual([(b["outcome"], b["front_mm"]) for b in refusals], [("refused", None)])

    def test_the_watchdog_stops_a_silent_move_after_exactly_500_ms(self):
        c = self.core()
        c.handle(0, "a", dgram(7, 5000, move(0, 1000)))
        c.handle(200 * MS, "a", dgram(7, 5001, {"kind": "heartbeat"}))
        r, e = c.handle(400 * MS, "a", dgram(7, 5001, {"kind": "heartbeat"}))
        self.assertEqual(e[0]["reason"], "replay")
        c.handle(500 * MS, "b", dgram(8, 6000, {"kind": "heartbeat"}))
        self.assertEqual(c.next_wakeup_us(), 700 * MS)
        self.assertEqual(c.poll(699 * MS), ([], []))
        r, e = c.poll(700 * MS)
        self.assertEqual(e[0]["kind"], "stop")
        self.assertEqual(e[0]["reason"], "watchdog")
        self.assertEqual(e[0]["silent_ms"], 500.0)
        self.assertEqual(replies_of(r)[0]["reason"], "watchdog")
        self.assertIsNone(c.motor.end)

    def test_stop_preempts_and_older_commands_cannot_restart_motion(self):
        c = self.core()
        c.handle(0, "a", dgram(7, 5000, move(0, 1000)))
        r, e = c.handle(100 * MS, "a", dgram(7, 5002, {"kind": "stop"}))
        got = replies_of(r)
        self.assertEqual((got[0]["seq"], got[0]["reason"]), (5000, "preempted"))
        self.assertEqual((got[1]["seq"], got[1]["outcome"]), (5002, "done"))
        self.assertEqual(e[0]["preempted_seq"], 5000)
        r, e = c.handle(150 * MS, "a", dgram(7, 5001, move(10, 0)))
        self.assertEqual(replies_of(r)[0]["reason"], "superseded")
        self.assertEqual(c.counters["moves_started"], 1)
        c.handle(200 * MS, "a", dgram(7, 5003, move(10, 0)))
        r, e = c.handle(210 * MS, "b", dgram(8, 6000, move(0, 10)))
        self.assertEqual(replies_of(r)[0]["reason"], "busy")

    def test_evicted_and_pre_restart_sessions_cannot_be_replayed(self):
        c = self.core(floor=0, max_sessions=2, speed=1000.0)
        old = dgram(1, 1000, move(0, 10))
        c.handle(0, "a", old)
        c.poll(100 * MS)
        c.handle(200 * MS, "b", dgram(2, 2000, {"kind": "heartbeat"}))
        r, e = c.handle(300 * MS, "c", dgram(3, 3000, {"kind": "heartbeat"}))
        self.assertEqual(e[0], {"kind": "session", "session": "%016x" % 3, "evicted": "%016x" % 1})
        self.assertEqual(c.floor, 1000)
        r, e = c.handle(400 * MS, "a", old)
        self.assertEqual(e[0]["reason"], "stale_session")
        r, e = c.handle(500 * MS, "d", dgram(4, 4000, move(0, 10)))
        self.assertEqual(e[1]["kind"], "move")
        c2 = self.core(floor=c.high_water)
        for d in (old, dgram(4, 4000, move(0, 10))):
            self.assertEqual(c2.handle(0, "a", d)[1][0]["reason"], "stale_session")

    def test_garbage_is_counted_and_never_moves_or_answers(self):
        c = self.core()
        rng = random.Random(1)
        good = bytearray(dgram(7, 5000, move(10, 100)))
        n = 0
        for _ in range(3000):
            if rng.random() < 0.5:
                data = bytearray(rng.randrange(256) for _ in range(rng.randrange(0, 120)))
                if data:
                    data[0] = 1
            else:
                data = bytearray(good)
                data[rng.randrange(len(data))] ^= 1 + rng.randrange(255)
                if rng.random() < 0.3:
                    data = data[: rng.randrange(len(data))]
            r, e = c.handle(0, "x", bytes(data))
            self.assertEqual(r, [])
            n += 1
        self.assertEqual(sum(c.rejected.values()), n)
        self.assertEqual(c.counters["moves_started"], 0)
        self.assertEqual(c.sessions, {})
        wrong = dgram(7, 5000, move(10, 100), key=b"\x01" * 32)
        self.assertEqual(c.handle(0, "x", wrong)[1][0]["reason"], "bad_mac")

    def test_authenticated_out_of_range_is_refused_by_seq(self):
        c = self.core()
        frame = bytearray([nb.VERSION, 7, 0xB8, 0x27, 0, 15, 0])
        data = bytes(frame + bytearray(nb.LinkKeys(KEY).tag(nb.AGENT_TO_ROBOT, frame)))
        r, e = c.handle(0, "a", data)
        self.assertEqual(replies_of(r)[0]["reason"], "out_of_range")
        self.assertEqual(replies_of(r)[0]["seq"], 5048)
        self.assertEqual(c.rejected["out_of_range"], 1)


class FakeSignal(object):
    def __init__(self):
        self.callbacks = []

    def connect(self, cb):
        self.callbacks.append(cb)
        return len(self.callbacks)

    def fire(self, value):
        for cb in self.callbacks:
            cb(value)


class FakeSubscriber(object):
    def __init__(self):
        self.signal = FakeSignal()


class FakeMemory(object):
    """ALMemory's qi interface: subscriber(name).signal.connect(callback), and getListData
    over ``values`` (a missing key raises, as NAOqi does)."""

    def __init__(self):
        self.subscribers = {}
        self.values = {}

    def getListData(self, keys):
        return [self.values[k] for k in keys]

    def set_front_laser(self, points):
        """The front laser's 15 segments, as (X, Y) in the laser's frame."""
        for i, (x, y) in enumerate(points):
            self.values[nb.FRONT_LASER_KEYS[2 * i]] = x
            self.values[nb.FRONT_LASER_KEYS[2 * i + 1]] = y

    def subscriber(self, name):
        return self.subscribers.setdefault(name, FakeSubscriber())

    def raise_event(self, name, value):
        if name in self.subscribers:
            self.subscribers[name].signal.fire(value)


class FakeMotion(object):
    """ALMotion as far as the bridge uses it. moveTo blocks for Pepper's time / speed, ends
    early on stopMove, and with ``fail_next`` raises ALMotion/MoveFailed halfway."""

    def __init__(self, memory, speed=1.0):
        self.memory = memory
        self.speed = speed
        self.calls = []
        self.protection = {"All": False}
        self.awake = True
        self.fail_next = False
        self._stopped = threading.Event()
        self._lock = threading.Lock()

    def _log(self, *call):
        with self._lock:
            self.calls.append(call)

    def setExternalCollisionProtectionEnabled(self, name, on):
        self._log("setExternalCollisionProtectionEnabled", name, on)
        self.protection[name] = bool(on)

    def getExternalCollisionProtectionEnabled(self, name):
        return self.protection[name]

    def robotIsWakeUp(self):
        return self.awake

    def moveTo(self, x, y, theta):
        self._log("moveTo", round(x, 6), round(y, 6), round(theta, 6))
        self._stopped.clear()
        duration = (abs(theta) / nb.PEPPER_TURN_SPEED_RADPS + abs(x) / nb.PEPPER_WALK_SPEED_MPS) / self.speed
        if self.fail_next:
            self.fail_next = False
            self._stopped.wait(duration / 2)
            self.memory.raise_event("ALMotion/MoveFailed", ["Obstacle detected", 1, [0.3, 0.0, 0.0]])
            return None
        self._stopped.wait(duration)
        return None

    def stopMove(self):
        self._log("stopMove")
        self._stopped.set()

    def moves(self):
        with self._lock:
            return [c[1:] for c in self.calls if c[0] == "moveTo"]

    def count(self, name):
        with self._lock:
            return sum(1 for c in self.calls if c[0] == name)


def wait_until(pred, secs=10.0):
    end = time.time() + secs
    while time.time() < end:
        if pred():
            return True
        time.sleep(0.005)
    return False


class AlMotionAdapter(unittest.TestCase):
    def setUp(self):
        self.memory = FakeMemory()
        self.motion = FakeMotion(self.memory, speed=20.0)
        self.motor = nb.AlMotionMotor(self.motion, self.memory)

    def test_collision_protection_is_enabled_and_moves_turn_then_walk(self):
        self.assertTrue(self.motion.protection["All"])
        self.assertIsNone(self.motor.start(0, -20, 300))
        result = []
        self.assertTrue(wait_until(lambda: result.append(self.motor.poll(0)) or result[-1][0] != "running"))
        self.assertEqual(result[-1], ("finished", None))
        self.assertEqual(self.motion.moves(),
                         [(0.0, 0.0, round(math.radians(-20), 6)), (0.3, 0.0, 0.0)])

    def test_move_failed_event_fails_the_move(self):
        self.motion.fail_next = True
        self.motor.start(0, 0, 500)
        result = []
        wait_until(lambda: result.append(self.motor.poll(0)) or result[-1][0] == "finished")
        self.assertEqual(result[-1], ("finished", "move_failed"))

    def test_stop_calls_stop_move_and_discards_the_result(self):
        self.motor.start(0, 0, 1000)
        self.assertEqual(self.motor.poll(0), ("running", None))
        self.motor.stop(0)
        self.assertEqual(self.motion.count("stopMove"), 1)
        time.sleep(0.05)
        self.assertEqual(self.motor.poll(0), ("idle", None))

    def test_the_front_laser_becomes_navcams_free_space_per_heading(self):
        # No laser keys in ALMemory: no reading.
        self.assertIsNone(self.motor.front_range_mm())
        # A wall 1.0 m ahead of the base (0.944 m ahead of the laser), seen by all 15
        # segments across +-30 deg.
        pts = []
        for i in range(15):
            a = math.radians(-30 + 60 * i / 14.0)
            t = 0.944 / math.cos(a)
            pts.append((t * math.cos(a), t * math.sin(a)))
        self.memory.set_front_laser(pts)
        f = self.motor.front_range_mm()
        self.assertEqual(len(f), 7)
        self.assertTrue(abs(f[3] - 1000) <= 1, f)
        # The +-30 deg corridors meet the wall's points at about 1.0 m along their own heading
        # too, the reading is symmetric, and never beyond the reach.
        self.assertEqual(f, f[::-1])
        self.assertTrue(all(800 <= v <= nb.FRONT_REACH_MM for v in f), f)
        # Nothing within reach: every heading at the reach.
        self.memory.set_front_laser([(5.0, 0.0)] * 15)
        self.assertEqual(self.motor.front_range_mm(), [nb.FRONT_REACH_MM] * 7)
        # Segments at the laser itself are no echo, not an obstacle 6 cm ahead; all of them
        # so: no reading at all.
        self.memory.set_front_laser([(0.0, 0.0)] * 7 + [(0.6, 0.0)] + [(0.0, 0.0)] * 7)
        self.assertEqual(self.motor.front_range_mm()[3], 656)
        self.memory.set_front_laser([(0.0, 0.0)] * 15)
        self.assertIsNone(self.motor.front_range_mm())

    def test_an_asleep_robot_or_disabled_protection_refuses(self):
        self.motion.awake = False
        self.assertEqual(self.motor.start(0, 0, 100), "not_ready")
        self.motion.awake = True
        self.motion.protection["All"] = False
        self.assertIsNone(self.motor.start(0, 0, 100), "re-enabled, then moves")
        self.assertTrue(self.motion.protection["All"])


class Sink(object):
    def write(self, s):
        pass

    def flush(self):
        pass


def navcam_bin():
    path = os.environ.get("NAVCAM_BIN") or os.path.join(ROOT, "target", "debug", "navcam")
    if not os.path.exists(path):
        raise AssertionError("navcam binary not found at %s: run `cargo build` first or set "
                             "NAVCAM_BIN" % path)
    return path


class LiveLoopback(unittest.TestCase):
    """The Rust link (`navcam send`) drives the bridge over UDP on 127.0.0.1."""

    speed = 10.0

    def setUp(self):
        self.bin = navcam_bin()
        self.dir = tempfile.mkdtemp()
        self.key = os.path.join(self.dir, "key")
        with open(self.key, "w") as f:
            f.write(binascii.hexlify(os.urandom(32)).decode() + "\n")
        os.chmod(self.key, 0o600)
        self.memory = FakeMemory()
        self.motion = FakeMotion(self.memory, speed=self.speed)
        motor = nb.AlMotionMotor(self.motion, self.memory)
        core = nb.RobotCore(nb.LinkKeys(nb.load_key(self.key)), motor, 0x99, nb.wallclock_us(),
                            nb.wallclock_us() - 5000000)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.addr = "127.0.0.1:%d" % self.sock.getsockname()[1]
        self.bridge = nb.Bridge(core, self.sock, out=Sink())
        self.thread = threading.Thread(target=self.bridge.serve_forever)
        self.thread.daemon = True
        self.thread.start()

    def tearDown(self):
        self.bridge.shutdown()
        self.thread.join(5)
        self.sock.close()
        shutil.rmtree(self.dir)

    def popen(self, *what):
        return subprocess.Popen([self.bin, "send", "--to", self.addr, "--key", self.key] + list(what),
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE)

    def send(self, *what):
        p = self.popen(*what)
        out, err = p.communicate()
        self.assertTrue(out, err)
        return p.returncode, json.loads(out.decode())

    def events(self, kind):
        return [e for e in list(self.bridge.events) if e["kind"] == kind]

    def test_the_rust_agent_drives_the_bridge(self):
        code, r = self.send("forward", "100")
        self.assertEqual((code, r["outcome"]), (0, "done"), r)
        code, r = self.send("turn", "-20")
        self.assertEqual(r["outcome"], "done", r)
        code, r = self.send("move", "30", "50")
        self.assertEqual(r["outcome"], "done", r)
        self.assertEqual(self.motion.moves(), [
            (0.1, 0.0, 0.0),
            (0.0, 0.0, round(math.radians(-20), 6)),
            (0.0, 0.0, round(math.radians(30), 6)),
            (0.05, 0.0, 0.0),
        ])
        code, r = self.send("stop")
        self.assertEqual(r["outcome"], "done", r)
        self.assertEqual(self.motion.count("stopMove"), 1)
        moves = self.events("move")
        self.assertEqual(len(moves), 3)
        self.assertEqual(len(set((m["session"], m["seq"]) for m in moves)), 3)

    def test_move_failed_becomes_a_failed_ack(self):
        self.motion.fail_next = True
        code, r = self.send("forward", "300")
        self.assertEqual((code, r["outcome"], r["reason"]), (3, "failed", "move_failed"), r)

    def test_a_killed_sender_is_stopped_by_the_watchdog(self):
        self.motion.speed = 1.0  # 1000 mm: 2.86 s
        p = self.popen("forward", "1000")
        self.assertTrue(wait_until(lambda: self.motion.moves()), "the move started")
        time.sleep(0.3)
        p.kill()
        p.communicate()
        self.assertTrue(wait_until(lambda: self.events("stop"), 5.0), "no watchdog stop")
        stop = self.events("stop")[0]
        self.assertEqual(stop["reason"], "watchdog")
        self.assertGreaterEqual(stop["silent_ms"], 500.0)
        self.assertEqual(self.motion.count("stopMove"), 1)
        self.assertEqual(self.events("done"), [])
        print("\nbridge watchdog stop %.1f ms after the killed sender's last datagram"
              % stop["silent_ms"])


if __name__ == "__main__":
    unittest.main(verbosity=2)
