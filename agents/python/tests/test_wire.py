"""The ctypes mirrors and the batch helpers: no iceoryx2 needed."""
import ctypes
import json
import math
import subprocess
import sys
import unittest

import _support
from columba_agent import layout, wire


def view(uav, nn, ne, no, informed):
    """A view as batch::tests makes them: numbered parts, the tail set when informed."""
    v = wire.View()
    v.version, v.uav, v.tick, v.t, v.incarnation = wire.WIRE_VERSION, uav, 42, 4.2, 3
    v.params.k_f = 1.5
    v.own.id = uav
    v.own.pos[0], v.own.pos[1], v.own.pos[2] = float(uav), 2.0, 3.0
    v.own_params.informed = 1 if informed else 0
    v.own_params.v_max = 30.0
    ctypes.memmove(ctypes.addressof(v.state), ctypes.addressof(wire.ControllerState.initial()), wire.STATE_ALL)
    v.state.temp_target[0], v.state.temp_target[1] = float(uav), 1.0
    if informed:
        v.state.stall_hist[5] = 7.0
        v.state.sensed_prev[1] = 9
    for k in range(nn):
        v.neighbours[k].id = 100 + k
    for k in range(ne):
        v.extra_leaders[k].id = 200 + k
    for k in range(no):
        v.obstacles[k].id = 300 + k
    v.n_neighbours, v.n_extra_leaders, v.n_obstacles = nn, ne, no
    return v


def batch(views, agent=2, stamp=77):
    buf = bytearray(wire.view_batch_words(len(views)) * 8)
    w = wire.ViewBatchWriter(buf, agent)
    for v in views:
        w.push(v)
    n = w.finish(stamp)
    return buf, n


class Layouts(unittest.TestCase):
    """docs/wire.md's tables and the Rust layouts_are_pinned tests."""

    def test_sizes_and_offsets_are_the_pinned_ones(self):
        s = ctypes.sizeof
        self.assertEqual(s(wire.Body), 80)
        self.assertEqual(s(wire.ObstacleWire), 56)
        self.assertEqual(s(wire.OwnParams), 72)
        self.assertEqual(s(wire.OlfatiParams), 120)
        self.assertEqual(s(wire.ControllerParams), 552)
        self.assertEqual(wire.ControllerParams.rules.offset, 416)
        self.assertEqual(wire.ControllerParams.olfati.offset, 432)
        self.assertEqual(s(wire.ControllerState), 96 + 8 * wire.STALL_SLOTS + 4 * wire.MAX_OBSTACLES)
        self.assertEqual(wire.ControllerState.stall_hist.offset, 96)
        self.assertEqual(wire.ControllerState.sensed_prev.offset, 1120)
        self.assertEqual(s(wire.View), 13392)
        for f, off in (("own", 48), ("params", 200), ("state", 752), ("neighbours", 2128), ("extra_leaders", 4688),
                       ("obstacles", 9808)):
            self.assertEqual(getattr(wire.View, f).offset, off, f)
        self.assertEqual(s(wire.Command), 1496)
        self.assertEqual(wire.Command.v_c.offset, 24)
        self.assertEqual(wire.Command.state.offset, 96)
        self.assertEqual(wire.Command.force.offset, 1472)
        self.assertEqual(s(wire.ViewBatch), 48 + 552)
        self.assertEqual(wire.ViewBatch.params.offset, 48)
        self.assertEqual(s(wire.ViewRecord), 176)
        self.assertEqual(wire.ViewRecord.own.offset, 24)
        self.assertEqual(wire.ViewRecord.own_params.offset, 104)
        self.assertEqual(s(wire.CommandBatch), 24)
        self.assertEqual((s(wire.RunInfo), ctypes.alignment(wire.RunInfo)), (136, 8))
        self.assertEqual(wire.RunInfo.dt_ctrl.offset, 16)
        self.assertEqual(wire.RunInfo.run_id.offset, 40)
        self.assertEqual(wire.RunInfo.scenario.offset, 72)
        self.assertEqual((s(wire.AgentInfo), ctypes.alignment(wire.AgentInfo)), (288, 8))
        for f, off in (("verdict_reason", 48), ("verdict_text", 72), ("rejected", 200), ("reject_value", 224),
                       ("reject_limit", 232), ("reject_reason", 248), ("reject_field", 272)):
            self.assertEqual(getattr(wire.AgentInfo, f).offset, off, f)
        self.assertEqual((wire.STATE_HEAD, wire.STATE_ALL), (96, 1376))
        self.assertEqual((s(wire.ViewWord), s(wire.CommandWord)), (8, 8))

    def test_the_type_names_are_the_pinned_ones(self):
        names = {n: l["type_name"] for n, l in layout.table().items()}
        self.assertEqual(names, {
            "Body": "columba.Body.v1",
            "ObstacleWire": "columba.Obstacle.v1",
            "OwnParams": "columba.OwnParams.v1",
            "ControllerParams": "columba.ControllerParams.v6",
            "OlfatiParams": "columba.OlfatiParams.v1",
            "ControllerState": "columba.ControllerState.v3",
            "View": "columba.View.v6",
            "Command": "columba.Command.v4",
            "ViewBatch": "",
            "ViewRecord": "",
            "CommandBatch": "",
            "RunInfo": "columba.RunInfo.v1",
            "AgentInfo": "columba.AgentInfo.v1",
        })
        self.assertEqual(wire.ViewWord.type_name(), "columba.ViewBatch.v2")
        self.assertEqual(wire.CommandWord.type_name(), "columba.CommandBatch.v1")

    def test_the_table_comes_from_the_ctypes_fields_in_order(self):
        t = layout.table()
        self.assertEqual(len(t), 13)
        for name, l in t.items():
            cls = getattr(wire, name)
            self.assertEqual([f[0] for f in l["fields"]], [f[0] for f in cls._fields_], name)
            end = 0
            for f, off, size in l["fields"]:
                self.assertGreaterEqual(off, end, f"{name}.{f}")
                self.assertLessEqual(off + size, l["size"], f"{name}.{f}")
                end = off + size
            self.assertEqual(l["size"] % l["align"], 0, name)
            self.assertEqual(l["align"], 8, name)
        cmd = dict((f[0], (f[1], f[2])) for f in t["Command"]["fields"])
        self.assertEqual(cmd["state"], (96, 1376))

    def test_python_m_layout_prints_the_table_as_json(self):
        out = subprocess.run([sys.executable, "-m", "columba_agent.layout"], capture_output=True, text=True,
                             env=_support.subprocess_env(), check=True).stdout
        self.assertEqual(json.loads(out), layout.table())

    def test_the_wire_and_layout_modules_import_without_iceoryx2(self):
        code = (
            "import sys; sys.modules['iceoryx2'] = None\n"
            "import columba_agent, columba_agent.wire, columba_agent.layout, columba_agent.space\n"
            "print(columba_agent.wire.WIRE_VERSION, len(columba_agent.layout.table()))\n"
            "try:\n"
            "    columba_agent.serve('r', [0], lambda v: None)\n"
            "except columba_agent.AgentError as e:\n"
            "    print('error:', e)\n"
        )
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                             env=_support.subprocess_env(), check=True).stdout
        self.assertIn("9 13", out)
        self.assertIn("error: the iceoryx2 Python package is not installed", out)


class Batches(unittest.TestCase):
    def test_a_batch_round_trips_each_view_at_the_length_of_what_it_holds(self):
        views = [view(4, 3, 0, 2, False), view(5, 32, 64, 64, True), view(6, 0, 0, 0, False)]
        buf, n = batch(views)
        self.assertEqual(n, wire.VIEW_BATCH_HEAD + wire.view_record_bytes(3, 0, 2, False)
                         + wire.view_record_bytes(32, 64, 64, True) + wire.view_record_bytes(0, 0, 0, False))
        self.assertEqual(wire.view_record_bytes(3, 0, 2, False), 176 + 96 + 3 * 80 + 2 * 56)
        head, records = wire.read_view_batch(memoryview(buf)[:n])
        with self.assertRaises(BufferError, msg="the records hold the buffer"):
            buf.extend(b"\0" * 8)
        self.assertEqual((head.version, head.agent, head.tick, head.n_views, head.bytes), (9, 2, 42, 3, n))
        self.assertEqual((head.t, head.incarnation, head.send_stamp_ns, head.params.k_f), (4.2, 3, 77, 1.5))
        for v, r in zip(views, records):
            rec = r.record
            self.assertEqual(rec.uav, v.uav)
            self.assertEqual(bytes(rec.own), bytes(v.own))
            self.assertEqual(bytes(rec.own_params), bytes(v.own_params))
            self.assertEqual([b.id for b in r.neighbours], [v.neighbours[k].id for k in range(v.n_neighbours)])
            self.assertEqual([b.id for b in r.extra_leaders], [v.extra_leaders[k].id for k in range(v.n_extra_leaders)])
            self.assertEqual([o.id for o in r.obstacles], [v.obstacles[k].id for k in range(v.n_obstacles)])
            st = r.state()
            expect = wire.ControllerState.from_buffer_copy(v.state)
            if not v.own_params.informed:
                self.assertEqual(r.state_bytes, wire.STATE_HEAD)
                ctypes.memset(ctypes.addressof(expect) + wire.STATE_HEAD, 0, wire.STATE_ALL - wire.STATE_HEAD)
            self.assertEqual(bytes(st), bytes(expect))

    def test_an_empty_batch_is_a_stop_and_a_full_buffer_refuses_more(self):
        buf = bytearray(wire.view_batch_words(1) * 8)
        n = wire.ViewBatchWriter(buf, 0).finish(1)
        head, records = wire.read_view_batch(buf)
        self.assertEqual((head.tick, head.n_views, head.bytes, records), (wire.STOP_TICK, 0, n, []))
        self.assertEqual(n, wire.VIEW_BATCH_HEAD)
        w = wire.ViewBatchWriter(buf, 0)
        w.push(view(0, 32, 64, 64, True))
        with self.assertRaises(wire.BatchError):
            w.push(view(1, 0, 0, 0, False))

    def test_malformed_batches_are_refused(self):
        buf, n = batch([view(0, 2, 1, 1, False)], agent=0)
        H = wire.VIEW_BATCH_HEAD

        def refused(b, what):
            with self.assertRaises(wire.BatchError, msg=what):
                wire.read_view_batch(b)

        refused(buf[: H - 8], "shorter than the header")
        refused(bytes(buf[: n - 8]), "shorter than it says")
        bad = bytearray(buf)
        ctypes.c_uint32.from_buffer(bad, H + 4).value = 999
        refused(bad, "a count beyond its capacity")
        bad = bytearray(buf)
        ctypes.c_uint32.from_buffer(bad, H + 4).value = 3
        refused(bad, "counts that disagree with the record's length")
        bad = bytearray(buf)
        ctypes.c_uint32.from_buffer(bad, wire.ViewBatch.n_views.offset).value = 2
        refused(bad, "more views said than there are")
        bad = bytearray(buf)
        ctypes.c_uint32.from_buffer(bad, H + wire.ViewRecord.state_bytes.offset).value = 100
        refused(bad, "a state length of neither head nor whole")
        bad = bytearray(buf[:n]) + bytearray(8)
        ctypes.c_uint32.from_buffer(bad, wire.ViewBatch.bytes.offset).value = n + 8
        refused(bad, "bytes after the last view")
        bad = bytearray(buf)
        ctypes.c_uint32.from_buffer(bad, wire.ViewBatch.bytes.offset).value = n + 4
        refused(bad, "a length that is not whole words")

    def test_commands_are_written_and_read_in_place(self):
        buf = bytearray(wire.command_batch_words(3) * 8)
        head, cmds = wire.command_slots(buf, 3)
        head.version, head.agent, head.tick = wire.WIRE_VERSION, 1, 9
        for k, c in enumerate(cmds):
            c.uav, c.v_c = 10 + k, float(k)
        head, cmds = wire.read_command_batch(buf, 3)
        self.assertEqual((head.agent, head.tick, head.n_commands), (1, 9, 3))
        self.assertEqual([c.uav for c in cmds], [10, 11, 12])
        self.assertEqual(wire.command_batch_words(3) * 8, 24 + 3 * 1496)
        with self.assertRaises(wire.BatchError):
            wire.read_command_batch(buf, 2)
        with self.assertRaises(wire.BatchError):
            wire.read_command_batch(buf[:-8], 3)
        with self.assertRaises(wire.BatchError):
            wire.command_slots(bytearray(100), 1)

    def test_a_hello_carries_the_secret_little_endian_in_its_stamps(self):
        secret = bytes(range(1, 17))
        c = wire.Command()
        c.v_c = 3.0
        wire.hello(c, 7, 2, secret)
        self.assertEqual((c.version, c.uav, c.tick, c.incarnation, c.v_c), (9, 7, wire.READY_TICK, 2, 0.0))
        self.assertEqual(c.recv_stamp_ns, 0x0807_0605_0403_0201)
        self.assertEqual(c.send_stamp_ns, 0x100F_0E0D_0C0B_0A09)

    def test_secrets_parse_from_hex_or_bytes(self):
        s = bytes(range(16))
        self.assertEqual(wire.parse_secret(" " + s.hex() + "\n"), s)
        self.assertEqual(wire.parse_secret(s), s)
        self.assertEqual(wire.parse_secret(s.hex().encode()), s)
        for bad in ("00", "zz" * 16, b"\xff" * 32):
            with self.assertRaises(ValueError):
                wire.parse_secret(bad)


class Text(unittest.TestCase):
    def test_text_is_cut_at_a_character_boundary_and_read_back(self):
        b = (ctypes.c_uint8 * 4)(*b"\xff" * 4)
        wire.put_text(b, "ab€c")
        self.assertEqual(bytes(b), b"ab\0\0")
        self.assertEqual(wire.text(b), "ab")
        wire.put_text(b, "hello world")
        self.assertEqual(wire.text(b), "hell")
        wire.put_text(b, "")
        self.assertEqual(wire.text(b), "")
        info = wire.AgentInfo.zeroed()
        self.assertEqual(info.expect_incarnation, wire.NO_INCARNATION)
        wire.put_text(info.verdict_reason, "wrong-secret")
        self.assertEqual(wire.text(info.verdict_reason), "wrong-secret")


class Validation(unittest.TestCase):
    def test_limits_are_the_hosts(self):
        op = wire.OwnParams()
        op.v_min, op.v_max, op.climb_max = 12.0, 25.0, 5.0
        c = wire.Command()
        c.v_c, c.psi_c, c.h_c = 18.0, math.pi, 110.0
        self.assertIsNone(wire.out_of_limits(c, op, 100.0, 2.0))
        c.h_c = 1100.0
        self.assertEqual(wire.out_of_limits(c, op, 100.0, 2.0), ("h_c", 1100.0, (90.0, 110.0)))
        c.kind = wire.DYNAMICS_POINT_MASS
        self.assertIsNone(wire.out_of_limits(c, op, 100.0, 2.0))
        c.u[1] = math.inf
        self.assertEqual(wire.not_finite(c), ("u[1]", math.inf))


if __name__ == "__main__":
    unittest.main()
