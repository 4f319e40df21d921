"""The emulator against the Modbus specs and the Robotiq manual, pinned by raw frames.

Every request is built here by hand (bytes and a CRC computed by a bitwise loop written in
this file, not the library's table), sent over a real pty or a loopback socket, and the
reply compared byte for byte with what the spec prescribes:

* Modbus Application Protocol V1.1b3 §6 (quantity limits -> exception 03, addresses -> 02,
  unknown function -> 01, FC23 validates both parts before it writes);
* Modbus over Serial Line V1.02 §2.5.1.1 (a frame ends after 3.5 character times of
  silence; broadcast = slave 0, executed and never answered);
* Modbus Messaging on TCP/IP V1.0b (MBAP length 2..254);
* Robotiq 3F manual §4.5 (gGTO = 0 while activating / changing mode / releasing; gIMC = 0
  during automatic release) and its Modbus TCP example (FC04 at 0x07D0).

Every socket binds 127.0.0.1 (port 0), every wait is bounded, nothing asserts a rate.
"""

import errno
import select
import socket
import struct
import threading
import time

import numpy as np
import pytest
import serial
from oracles import hx, modbus_crc, rtu

from multifinger.hardware.driver import Robotiq3F
from multifinger.hardware.emulator import Emulator, TcpServer
from multifinger.plants.base import PlantError
from multifinger.plants.robotiq import open_plant

pytestmark = pytest.mark.timeout(60)


crc = modbus_crc


def mbap(tid: int, unit: int, pdu: bytes) -> bytes:
    return struct.pack(">HHHB", tid, 0, len(pdu) + 1, unit) + pdu


class Clock:
    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t


def read_n(ser: serial.Serial, n: int, timeout: float = 2.0) -> bytes:
    out = bytearray()
    t_end = time.monotonic() + timeout
    while len(out) < n and time.monotonic() < t_end:
        out += ser.read(n - len(out))
    return bytes(out)


def quiet(ser: serial.Serial, wait: float = 0.15) -> bytes:
    """Whatever arrives within ``wait`` s (b"" when the emulator stays silent)."""
    time.sleep(wait)
    return ser.read(4096)


def unanswered(emu: Emulator, ser: serial.Serial, frame: bytes) -> bytes:
    """Send ``frame``, wait until the emulator has dealt with it (its own frame count; any
    reply is written by then), return what came back (b"": no reply)."""
    n0 = emu.service.stats.frames
    ser.write(frame)
    t_end = time.monotonic() + 3.0
    while emu.service.stats.frames <= n0:
        assert time.monotonic() < t_end, "the emulator never dealt with the frame"
        time.sleep(0.001)
    return ser.read(4096)


STATUS1 = rtu("09 03 07 D0 00 01")  # read 1 status register
STATUS_RESET = rtu("09 03 02 00 00")  # ... of a gripper in reset


@pytest.fixture
def line():
    """(emulator, serial) over a pty; 115200-baud line timing."""
    with Emulator(rtu=True, baud=115200, activation_time=10.0) as emu:  # stays activating
        with serial.Serial(emu.rtu_path, 115200, timeout=0.05) as ser:
            yield emu, ser


def ask(ser: serial.Serial, frame: bytes, n: int) -> bytes:
    ser.reset_input_buffer()
    ser.write(frame)
    return read_n(ser, n)


def exc(fc: int, code: int) -> bytes:
    return rtu(bytes((9, fc | 0x80, code)))


# --------------------------------------------------------------------------- FC23
def test_fc23_with_illegal_read_address_writes_nothing(line):
    emu, ser = line
    # write rACT = 1 (activation) to 0x03E8, read 1 register at 0x0000 (outside the map)
    req = rtu("09 17 0000 0001 03E8 0003 06 0100 0000 0000")
    assert ask(ser, req, 5) == exc(0x17, 2)
    assert emu.model.cmd.rACT == 0
    assert ask(ser, STATUS1, 7) == STATUS_RESET  # gACT = 0: never activated
    # an illegal write address with a legal read: nothing written either
    req = rtu("09 17 07D0 0001 07D0 0003 06 0100 0000 0000")
    assert ask(ser, req, 5) == exc(0x17, 2)
    assert ask(ser, STATUS1, 7) == STATUS_RESET
    # the same activation with both parts legal is executed: gACT = 1, gIMC = 1
    req = rtu("09 17 07D0 0001 03E8 0003 06 0100 0000 0000")
    assert ask(ser, req, 7) == rtu("09 17 02 1100")


@pytest.mark.parametrize("read_qty,write_qty", [(0, 3), (126, 3), (1, 0), (1, 122)])
def test_fc23_quantity_out_of_range_is_exception_03(line, read_qty, write_qty):
    emu, ser = line
    data = bytes(2 * write_qty) if write_qty else b""
    if data:
        data = b"\x01" + data[1:]  # rACT = 1 in the first register
    body = struct.pack(">BBHHHHB", 9, 0x17, 0x07D0, read_qty, 0x03E8, write_qty, len(data)) + data
    assert ask(ser, body + crc(body), 5) == exc(0x17, 3)
    assert emu.model.cmd.rACT == 0


def test_fc23_byte_count_mismatch_is_exception_03(line):
    emu, ser = line
    assert ask(ser, rtu("09 17 07D0 0001 03E8 0002 06 0100 0000 0000"), 5) == exc(0x17, 3)
    assert emu.model.cmd.rACT == 0


# --------------------------------------------------------------------------- quantities
@pytest.mark.parametrize("qty", [0, 124])
def test_fc16_quantity_out_of_range_is_exception_03(line, qty):
    emu, ser = line
    data = b"\x01" + bytes(2 * qty - 1) if qty else b""
    body = struct.pack(">BBHHB", 9, 0x10, 0x03E8, qty, len(data) & 0xFF) + data
    assert ask(ser, body + crc(body), 5) == exc(0x10, 3)
    assert emu.model.cmd.rACT == 0


def test_fc16_beyond_the_map_is_exception_02_and_byte_count_03(line):
    emu, ser = line
    assert ask(ser, rtu("09 10 03E8 0009 12" + "0100" + "00" * 16), 5) == exc(0x10, 2)
    assert ask(ser, rtu("09 10 03E8 0001 04 0100 0000"), 5) == exc(0x10, 3)
    assert emu.model.cmd.rACT == 0


@pytest.mark.parametrize("fc", [3, 4])
@pytest.mark.parametrize("qty,code", [(0, 3), (126, 3), (0xFFFF, 3), (9, 2)])
def test_read_quantity(line, fc, qty, code):
    _, ser = line
    body = struct.pack(">BBHH", 9, fc, 0x07D0, qty)
    assert ask(ser, body + crc(body), 5) == exc(fc, code)


def test_read_of_eight_status_registers_fc03_and_fc04(line):
    _, ser = line
    for fc in (3, 4):
        reply = ask(ser, rtu(f"09 {fc:02X} 07D0 0008"), 21)
        assert reply == rtu(bytes((9, fc, 16)) + reply[3:19])


# --------------------------------------------------------------------------- RTU framing
@pytest.mark.parametrize("fc", [0x01, 0x05, 0x2B, 0x41, 0x7F])
def test_rtu_unknown_function_is_exception_01(line, fc):
    _, ser = line
    assert ask(ser, rtu(bytes((9, fc, 0x00, 0x01))), 5) == exc(fc, 1)
    assert ask(ser, STATUS1, 7) == STATUS_RESET


def test_rtu_fragment_does_not_swallow_the_next_frame(line):
    emu, ser = line
    ser.write(STATUS1[:5])  # a truncated request ...
    time.sleep(0.002)  # ... then 2 ms of silence (3.5 chars at 115200 baud = 0.30 ms)
    ser.write(STATUS1)
    assert read_n(ser, 7) == STATUS_RESET
    assert quiet(ser) == b""  # and nothing else
    assert emu.service.stats.crc_errors + emu.service.stats.discarded_bytes >= 1


def test_rtu_fragment_glued_to_a_frame_is_resynchronised(line):
    # a pty does not keep the silence when the server reads late: a burst that fails its
    # CRC but ends in a complete valid request is answered for that request (documented)
    _, ser = line
    ser.write(STATUS1[:5] + STATUS1)
    assert read_n(ser, 7) == STATUS_RESET
    assert quiet(ser) == b""


def test_rtu_frame_with_trailing_bytes_is_one_bad_frame(line):
    # no silence between the CRC and the extra bytes: one 10-byte frame whose CRC fails
    emu, ser = line
    assert unanswered(emu, ser, STATUS1 + hx("EE EE")) == b""
    assert emu.service.stats.crc_errors == 1
    assert ask(ser, STATUS1, 7) == STATUS_RESET


def test_rtu_bad_crc_and_other_slave_are_ignored(line):
    emu, ser = line
    assert unanswered(emu, ser, STATUS1[:-1] + bytes((STATUS1[-1] ^ 1,))) == b""
    assert unanswered(emu, ser, rtu("08 03 07D0 0001")) == b""
    assert ask(ser, STATUS1, 7) == STATUS_RESET


def test_rtu_broadcast_write_is_executed_and_not_answered(line):
    emu, ser = line
    # activation, to every slave
    assert unanswered(emu, ser, rtu("00 10 03E8 0003 06 0100 0000 0000")) == b""
    assert emu.model.cmd.rACT == 1 and emu.service.stats.broadcasts == 1
    assert ask(ser, STATUS1, 7) == rtu("09 03 02 1100")  # activating: gACT = 1, gIMC = 1
    assert unanswered(emu, ser, rtu("00 03 07D0 0001")) == b""  # a broadcast read: ignored
    assert unanswered(emu, ser, rtu("00 06 03E8 0000")) == b""  # FC06 broadcast: reset
    assert emu.model.cmd.rACT == 0 and emu.service.stats.broadcasts == 2


# --------------------------------------------------------------------------- manual §4.5
def _server_with_clock():
    clk = Clock()
    emu = Emulator(rtu=True, baud=None, activation_time=0.5, clock=clk).start()
    return emu, clk


def test_gGTO_is_0_while_activating_and_changing_mode():
    emu, clk = _server_with_clock()
    try:
        with serial.Serial(emu.rtu_path, 115200, timeout=0.05) as ser:
            # rACT = 1 and rGTO = 1 at once: activation runs, the go-to waits (fault 0x05)
            assert ask(ser, rtu("09 10 03E8 0002 04 0900 0000"), 8) == rtu("09 10 03E8 0002")
            # byte 0 = 0x11: gACT = 1, gIMC = 1 (activating), gGTO = 0; gFLT = 0x05
            assert ask(ser, rtu("09 03 07D0 0002"), 9) == rtu("09 03 04 1100 0500")
            clk.t += 1.0
            # activation complete: gIMC = 3 and now gGTO = 1 (0x39 | gSTA)
            st = ask(ser, rtu("09 03 07D0 0002"), 9)
            assert st[3] & 0x3F == 0x39 and st[5] == 0
            # mode change to pinch (rMOD = 1): gIMC = 2, gGTO = 0 until it is done
            assert ask(ser, rtu("09 06 03E8 0B00"), 8) == rtu("09 06 03E8 0B00")
            clk.t += 0.01
            st = ask(ser, rtu("09 03 07D0 0001"), 7)
            assert st[3] & 0x3F == 0x23  # gACT = 1, gMOD = 1, gGTO = 0, gIMC = 2
            clk.t += 1.0
            st = ask(ser, rtu("09 03 07D0 0001"), 7)
            assert st[3] & 0x3F == 0x3B  # gACT, gMOD = 1, gGTO = 1, gIMC = 3
    finally:
        emu.close()


def test_gIMC_and_gGTO_are_0_during_automatic_release():
    emu, clk = _server_with_clock()
    try:
        with serial.Serial(emu.rtu_path, 115200, timeout=0.05) as ser:
            ask(ser, rtu("09 10 03E8 0001 02 0100"), 8)  # activate
            clk.t += 1.0
            # go to 100 on every motor (rICF, rICS), full speed
            req = rtu("09 10 03E8 0008 10 090C 0064 FF00 64FF 0064 FF00 64FF 0000")
            assert ask(ser, req, 8) == rtu("09 10 03E8 0008")
            clk.t += 1.0
            st = ask(ser, rtu("09 03 07D0 0002"), 9)
            assert st[3] == 0xF9 and st[5] == 0  # all at request: gSTA = 3, gIMC = 3, gGTO
            assert ask(ser, rtu("09 06 03E8 190C"), 8) == rtu("09 06 03E8 190C")  # + rATR
            clk.t += 0.1
            # releasing: gACT = 1, gGTO = 0, gIMC = 0, gSTA = 0; gFLT = 0x0B (byte 3: the
            # position request echo of finger A, 0x64)
            assert ask(ser, rtu("09 03 07D0 0002"), 9) == rtu("09 03 04 0100 0B64")
            clk.t += 30.0
            # released: still gIMC = 0, gGTO = 0; gFLT = 0x0F (reset + activation required)
            assert ask(ser, rtu("09 03 07D0 0002"), 9) == rtu("09 03 04 0100 0F64")
    finally:
        emu.close()


def test_deactivation_is_reported_as_activation_lost():
    # docs/hardware.md, fault injection table: deactivate -> PlantError "activation..."
    plant = open_plant("emulator", h=0.01, transport="tcp", activation_time=0.05)
    try:
        plant.read()
        plant.command(np.array([0.3, 0.3, 0.3, 0.0]))  # rGTO = 1: the gripper shows 0x07
        plant.emulator.inject("deactivate")
        with pytest.raises(PlantError) as ei:
            plant.read()
        msg = str(ei.value)
        assert msg.startswith("Robotiq gripper activation_lost: activation lost (gACT=0")
        assert "0x07" in msg and msg.endswith("fingers stopped")
        assert plant.events[-1][1] == "activation_lost"
        assert plant.emulator.model.cmd.rGTO == 0
    finally:
        plant.close()


# --------------------------------------------------------------------------- TCP
def _tcp_server(**kw):
    emu = Emulator(tcp=("127.0.0.1", 0), activation_time=0.05, **kw).start()
    return emu, emu.tcp_address


def _closed_by_peer(sock: socket.socket, timeout: float = 3.0) -> bool:
    """True once the peer has closed the connection (EOF or reset) within ``timeout``."""
    sock.settimeout(timeout)
    try:
        return sock.recv(4096) == b""
    except ConnectionResetError:
        return True
    except TimeoutError:
        return False


def _request(sock: socket.socket, tid: int = 1) -> bytes:
    sock.sendall(mbap(tid, 9, hx("03 07D0 0001")))
    sock.settimeout(3.0)
    out = b""
    while len(out) < 11:
        chunk = sock.recv(11 - len(out))
        if not chunk:
            break
        out += chunk
    return out


@pytest.mark.parametrize("length", [0, 1, 255, 300, 0xFFFF])
def test_tcp_mbap_length_outside_the_spec_closes(length):
    emu, addr = _tcp_server()
    try:
        with socket.create_connection(addr, timeout=2) as s:
            s.sendall(struct.pack(">HHHB", 7, 0, length, 9) + hx("03 07D0 0001"))
            assert _closed_by_peer(s)
        assert emu.service.stats.tcp_bad_header == 1
        with socket.create_connection(addr, timeout=2) as s:  # the server carries on
            assert _request(s) == mbap(1, 9, hx("03 02 0000"))
    finally:
        emu.close()


def test_tcp_protocol_id_other_than_0_closes():
    emu, addr = _tcp_server()
    try:
        with socket.create_connection(addr, timeout=2) as s:
            s.sendall(struct.pack(">HHHB", 7, 1, 6, 9) + hx("03 07D0 0001"))
            assert _closed_by_peer(s)
    finally:
        emu.close()


def test_tcp_listen_backlog_takes_100_simultaneous_clients():
    # the server is built but not started: nothing accepts, so every handshake that
    # completes is queued by the listen backlog (a backlog of 4 queues 5)
    from multifinger.hardware.emulator import FaultInjector, GripperModel, RegisterServer

    srv = TcpServer(RegisterServer(GripperModel()), FaultInjector(), host="127.0.0.1")
    clients = []
    try:
        for _ in range(100):
            c = socket.socket()
            c.setblocking(False)
            err = c.connect_ex((srv.host, srv.port))
            assert err in (0, errno.EINPROGRESS)
            clients.append(c)
        pending = set(clients)
        t_end = time.monotonic() + 5.0
        while pending and time.monotonic() < t_end:
            _, w, _ = select.select([], list(pending), [], 0.1)
            for c in w:
                if c.getsockopt(socket.SOL_SOCKET, socket.SO_ERROR) == 0:
                    pending.discard(c)
        assert not pending, f"{len(pending)} of 100 clients never connected"
    finally:
        for c in clients:
            c.close()
        srv.close()


def test_tcp_connection_limit():
    emu, addr = _tcp_server(max_connections=4)
    socks = []
    try:
        for k in range(4):
            s = socket.create_connection(addr, timeout=2)
            assert _request(s, k + 1) == mbap(k + 1, 9, hx("03 02 0000"))
            socks.append(s)
        extra = socket.create_connection(addr, timeout=2)
        assert _closed_by_peer(extra)  # accepted and closed at once
        extra.close()
        assert emu.service.stats.tcp_refused == 1
        assert emu.tcp.connections == 4
        for s in socks:  # the four are still served
            assert _request(s, 9)[:2] == b"\x00\x09"
        socks.pop().close()
        t_end = time.monotonic() + 3.0
        while emu.tcp.connections > 3 and time.monotonic() < t_end:
            time.sleep(0.01)
        with socket.create_connection(addr, timeout=2) as s:  # a slot is free again
            assert _request(s, 5) == mbap(5, 9, hx("03 02 0000"))
    finally:
        for s in socks:
            s.close()
        emu.close()


def test_tcp_idle_connection_is_closed():
    emu, addr = _tcp_server(idle_timeout=0.3)
    try:
        with socket.create_connection(addr, timeout=2) as s:
            assert _request(s) == mbap(1, 9, hx("03 02 0000"))
            assert _closed_by_peer(s, timeout=5.0)
        assert emu.service.stats.tcp_idle_closed == 1
        t_end = time.monotonic() + 3.0
        while emu.tcp.connections and time.monotonic() < t_end:
            time.sleep(0.01)
        assert emu.tcp.connections == 0
    finally:
        emu.close()


def test_tcp_connection_list_is_pruned_after_3000_cycles():
    emu, addr = _tcp_server()
    threads_before = threading.active_count()
    try:
        for k in range(3000):
            with socket.create_connection(addr, timeout=2) as s:
                if k % 10 == 0:  # every tenth one is served a request too
                    assert _request(s, k & 0xFFFF)[6:] == hx("09 03 02 0000")
        t_end = time.monotonic() + 5.0
        while emu.tcp.connections and time.monotonic() < t_end:
            time.sleep(0.01)
        assert emu.tcp.connections == 0  # counted objects: no closed socket kept
        assert threading.active_count() <= threads_before + 1
    finally:
        emu.close()


# --------------------------------------------------------------------------- FC04 status
class ScriptedTcpGripper:
    """Plays the manual's Modbus TCP gripper (unit 2): records each request, answers the
    manual's frame for it with the client's transaction id."""

    def __init__(self, answers: dict[bytes, bytes]):
        self.answers, self.seen = answers, []
        self.sock = socket.socket()
        self.sock.bind(("127.0.0.1", 0))
        self.sock.listen(1)
        self.sock.settimeout(3.0)
        self.addr = self.sock.getsockname()
        self.th = threading.Thread(target=self._run, daemon=True)
        self.th.start()

    def _run(self):
        try:
            conn, _ = self.sock.accept()
        except OSError:
            return
        with conn:
            conn.settimeout(3.0)
            while True:
                try:
                    head = conn.recv(7)
                    if len(head) < 7:
                        return
                    body = conn.recv(struct.unpack(">H", head[4:6])[0] - 1)
                except OSError:
                    return
                self.seen.append(head + body)
                reply = self.answers[head[2:] + body]
                conn.sendall(head[:2] + reply)

    def close(self):
        self.sock.close()
        self.th.join(3)


def test_driver_reads_the_status_with_fc04_at_0x07D0_as_in_the_manual():
    # manual, Modbus TCP example, step 2: "45 33 00 00 00 06 02 04 07 D0 00 01" and the
    # answer "45 33 00 00 00 05 02 04 02 11 00" (activation in progress)
    req = hx("00 00 00 06 02 04 07 D0 00 01")
    g = ScriptedTcpGripper({req: hx("00 00 00 05 02 04 02 11 00")})
    try:
        with Robotiq3F.tcp(*g.addr, unit=2, read_fc=4, timeout=1.0) as drv:
            st = drv.read_status(1)
        assert g.seen and g.seen[0][2:] == req
        assert st.gACT == 1 and st.gIMC == 1 and st.gGTO == 0
    finally:
        g.close()


def test_open_plant_read_fc_option():
    with pytest.raises(ValueError, match="read_fc"):
        open_plant("emulator", h=0.01, transport="tcp", read_fc=5)
    plant = open_plant("emulator", h=0.01, transport="tcp", read_fc=4, activation_time=0.05)
    try:
        assert plant.driver.read_fc == 4
        m = plant.read()
        plant.command(np.array([0.5, 0.0, 0.0, 0.0]))
        for _ in range(10):
            m = plant.read()
            plant.command(np.array([0.5, 0.0, 0.0, 0.0]))
        assert m.truth["position_request_echo"][0] > 0  # FC04 status, live
    finally:
        plant.close()
