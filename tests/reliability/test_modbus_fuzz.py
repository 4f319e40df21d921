"""Fuzzed Modbus frames against the emulator, RTU over a pty and TCP over loopback.

Frames come from a seeded ``numpy.random.Generator``: mostly well-formed requests with
mutated function codes, addresses, quantities, byte counts and lengths (the boundaries of
the spec are drawn on purpose), plus raw random PDUs; on RTU also broadcast, foreign slave
ids, corrupted CRCs and truncated frames; on TCP foreign unit ids, protocol ids and MBAP
lengths outside the spec.

The oracle is written here, from the specs, not from the emulator: the Modbus application
protocol's validation order (function 01, quantities and lengths 03, addresses 02), the
register map of docs/hardware.md (outputs 0x03E8..0x03EF, FC03 reads them back with reserved
bits as 0; the status 0x07D0..0x07D7 by FC03, FC04 and FC23's read), RTU rules (bad CRC,
foreign slave or slave 0 -> no reply; a slave-0 write is executed; a burst whose CRC fails
but ends in a complete valid frame is answered for that frame -- documented) and TCP rules
(MBAP length outside 2..254 or protocol id != 0 -> connection closed; foreign unit ->
no reply).  A shadow of the output registers follows every write the oracle accepts, so
each read-back is checked byte for byte.  Every reply must be exactly the oracle's (CRC
valid, slave / unit and transaction id echoed); a missing, extra or different reply is a
failure, and so is a server that stops answering.  After the fuzz a driver session must
still work.
"""

import socket
import struct
import time

import numpy as np
import pytest
import serial
from oracles import modbus_crc

from multifinger.hardware.driver import Robotiq3F
from multifinger.hardware.emulator import Emulator

pytestmark = pytest.mark.timeout(240)

N_RTU = 1200
N_TCP = 1200
OUT, STS = 0x03E8, 0x07D0
KNOWN = (3, 4, 6, 16, 23)
FAULT_CODES = {0x00, 0x05, 0x06, 0x07, 0x09, 0x0A, 0x0B, 0x0D, 0x0E, 0x0F}


crc = modbus_crc


def crc_ok(frame: bytes) -> bool:
    return len(frame) >= 4 and crc(frame[:-2]) == frame[-2:]


# --------------------------------------------------------------------------- the oracle
class Oracle:
    """What a spec-conforming gripper with the docs' register map answers."""

    def __init__(self):
        self.out = bytearray(16)  # the output registers as the device holds them

    def _store(self, addr: int, data: bytes) -> None:
        k = 2 * (addr - OUT)
        self.out[k:k + len(data)] = data
        self.out[0] &= 0x1F  # reserved bits of the action request ...
        self.out[1] &= 0x0F  # ... and of the gripper options read back as 0
        self.out[2] = self.out[15] = 0  # reserved bytes

    def reply(self, pdu: bytes, execute: bool = True):
        """The reply PDU, ("status", n) for a status read (content live), or None."""
        fc = pdu[0]

        def ex(code):
            return bytes(((fc | 0x80) & 0xFF, code))

        if fc not in KNOWN:
            return ex(1)
        if fc in (3, 4, 6) and len(pdu) != 5:
            return ex(3)
        if fc in (3, 4):
            a, n = struct.unpack(">HH", pdu[1:5])
            if not 1 <= n <= 125:
                return ex(3)
            if STS <= a and a + n <= STS + 8:
                return ("status", fc, a, n)
            if fc == 3 and OUT <= a and a + n <= OUT + 8:
                k = 2 * (a - OUT)
                return bytes((3, 2 * n)) + bytes(self.out[k:k + 2 * n])
            return ex(2)
        if fc == 6:
            a = struct.unpack(">H", pdu[1:3])[0]
            if not OUT <= a < OUT + 8:
                return ex(2)
            if execute:
                self._store(a, pdu[3:5])
            return pdu
        if fc == 16:
            if len(pdu) < 6:
                return ex(3)
            a, n, nb = struct.unpack(">HHB", pdu[1:6])
            if not 1 <= n <= 123 or nb != 2 * n or len(pdu) != 6 + nb:
                return ex(3)
            if not (OUT <= a and a + n <= OUT + 8):
                return ex(2)
            if execute:
                self._store(a, pdu[6:])
            return pdu[:5]
        # FC23
        if len(pdu) < 10:
            return ex(3)
        ra, rn, wa, wn, nb = struct.unpack(">HHHHB", pdu[1:10])
        if not 1 <= rn <= 125 or not 1 <= wn <= 121 or nb != 2 * wn or len(pdu) != 10 + nb:
            return ex(3)
        if not (STS <= ra and ra + rn <= STS + 8) or not (OUT <= wa and wa + wn <= OUT + 8):
            return ex(2)
        if execute:
            self._store(wa, pdu[10:])
        return ("status", 23, ra, rn)

    def broadcast(self, pdu: bytes) -> None:
        if pdu[0] in (6, 16):
            self.reply(pdu)  # executed if legal, never answered


def known_length(pdu: bytes) -> int | None:
    """PDU length a request of a known function code must have (from its header)."""
    if not pdu:
        return None
    if pdu[0] in (3, 4, 6):
        return 5
    if pdu[0] == 16 and len(pdu) >= 6:
        return 6 + pdu[5]
    if pdu[0] == 23 and len(pdu) >= 10:
        return 10 + pdu[9]
    return None


def rtu_target(frame: bytes) -> bytes | None:
    """The frame a burst is taken for: itself if its CRC holds, else its shortest tail that
    is a complete valid request of a known function (documented resynchronisation)."""
    if len(frame) < 4:
        return None
    if crc_ok(frame):
        return frame
    for i in range(len(frame) - 4, 0, -1):
        tail = frame[i:]
        if known_length(tail[1:]) == len(tail) - 3 and crc_ok(tail):
            return tail
    return None


def check_reply(expect, got: bytes, what: str) -> None:
    """``got`` (reply PDU) against the oracle's ``expect``."""
    if isinstance(expect, tuple):
        _, fc, a, n = expect
        assert len(got) == 2 + 2 * n and got[0] == fc and got[1] == 2 * n, (what, got.hex())
        if a == STS and n >= 2:
            assert got[4] in FAULT_CODES, (what, got.hex())  # gFLT: a documented code
    else:
        assert got == expect, (what, got.hex(" "), expect.hex(" "))


# --------------------------------------------------------------------------- generators
def gen_pdu(rng: np.random.Generator) -> bytes:
    def addr():
        base = int(rng.choice([OUT, STS, 0, int(rng.integers(0, 0x10000))]))
        return (base + int(rng.integers(-2, 10))) & 0xFFFF

    def qty():
        return int(rng.choice([0, 1, 2, 3, 7, 8, 9, 121, 122, 123, 124, 125, 126, 0xFFFF,
                               int(rng.integers(1, 9))]))

    def data(n):
        return rng.integers(0, 256, n).astype(np.uint8).tobytes()

    def count(n):  # byte count: mostly right
        return 2 * n & 0xFF if rng.random() < 0.85 else int(rng.integers(0, 256))

    def jiggle(pdu):  # sometimes a byte short or one too many
        r = rng.random()
        if r < 0.05 and len(pdu) > 1:
            return pdu[:-1]
        if r < 0.10:
            return pdu + data(1)
        return pdu

    kind = rng.choice(["legal", "read", "fc16", "fc06", "fc23", "unknown", "random"],
                      p=[0.3, 0.15, 0.15, 0.07, 0.15, 0.08, 0.1])
    if kind == "legal":  # inside the register map (random data): a normal reply is due
        fc = int(rng.choice(KNOWN))
        off = int(rng.integers(0, 8))
        n = int(rng.integers(1, 9 - off))
        if fc in (3, 4):
            base = STS if fc == 4 or rng.random() < 0.5 else OUT
            return struct.pack(">BHH", fc, base + off, n)
        if fc == 6:
            return struct.pack(">BHH", 6, OUT + off, int(rng.integers(0, 0x10000)))
        if fc == 16:
            return struct.pack(">BHHB", 16, OUT + off, n, 2 * n) + data(2 * n)
        rn = int(rng.integers(1, 9))
        return (struct.pack(">BHHHHB", 23, STS + 8 - rn, rn, OUT + off, n, 2 * n)
                + data(2 * n))
    if kind == "read":
        fc = int(rng.choice([3, 4]))
        return jiggle(struct.pack(">BHH", fc, addr(), qty()))
    if kind == "fc06":
        return jiggle(struct.pack(">BHH", 6, addr(), int(rng.integers(0, 0x10000))))
    if kind == "fc16":
        n = qty() if rng.random() < 0.3 else int(rng.integers(1, 9))
        n_data = min(2 * n, 250)
        return jiggle(struct.pack(">BHHB", 16, addr(), n & 0xFFFF, count(n)) + data(n_data))
    if kind == "fc23":
        wn = qty() if rng.random() < 0.3 else int(rng.integers(1, 9))
        n_data = min(2 * wn, 240)
        return jiggle(struct.pack(">BHHHHB", 23, addr(), qty(), addr(), wn & 0xFFFF, count(wn))
                      + data(n_data))
    if kind == "unknown":
        fc = int(rng.choice([f for f in range(256) if f not in KNOWN]))
        return bytes((fc,)) + data(int(rng.integers(0, 8)))
    return data(int(rng.integers(1, 24)))


def gen_rtu(rng: np.random.Generator) -> bytes:
    slave = int(rng.choice([9, 0, int(rng.integers(1, 248))], p=[0.85, 0.07, 0.08]))
    body = bytes((slave,)) + gen_pdu(rng)
    frame = body + crc(body)
    r = rng.random()
    if r < 0.08:  # corrupted CRC or byte
        i = int(rng.integers(0, len(frame)))
        frame = frame[:i] + bytes((frame[i] ^ int(rng.integers(1, 256)),)) + frame[i + 1:]
    elif r < 0.12:  # truncated
        frame = frame[:int(rng.integers(1, len(frame)))]
    return frame


def gen_tcp(rng: np.random.Generator) -> tuple[bytes, int, int, int, bytes]:
    pdu = gen_pdu(rng)
    tid = int(rng.integers(0, 0x10000))
    proto = 0 if rng.random() < 0.98 else int(rng.integers(1, 0x10000))
    unit = int(rng.choice([9, 0, 255, int(rng.integers(1, 255))], p=[0.8, 0.05, 0.05, 0.1]))
    length = len(pdu) + 1
    if rng.random() < 0.03:
        length = int(rng.choice([0, 1, 255, 256, 0xFFFF]))
    return struct.pack(">HHHB", tid, proto, length, unit) + pdu, tid, proto, length, pdu


# --------------------------------------------------------------------------- helpers
def wait_frames(emu: Emulator, n: int, timeout: float = 3.0) -> None:
    """Until the emulator has dealt with ``n`` frames (a hang fails the test)."""
    t_end = time.monotonic() + timeout
    while emu.service.stats.frames < n:
        assert time.monotonic() < t_end, f"emulator hung: {emu.service.stats}"
        time.sleep(0.0002)


def driver_session_works(drv: Robotiq3F) -> None:
    drv.activate(timeout=5)
    drv.set_individual(True, True)
    drv.goto_bytes([120, 0, 0, 137], [255, 0, 0, 255])
    st = drv.read_status()
    assert st.activated and st.gFLT == 0 and st.position_echo[0] == 120


# --------------------------------------------------------------------------- the fuzz
def test_rtu_fuzz_no_crash_hang_or_wrong_reply():
    rng = np.random.default_rng(20240613)
    oracle = Oracle()
    counts = {"answered": 0, "silent": 0, "exceptions": 0}
    with Emulator(rtu=True, baud=None, activation_time=0.05) as emu:
        with serial.Serial(emu.rtu_path, 115200, timeout=0) as ser:
            for k in range(N_RTU):
                frame = gen_rtu(rng)
                target = rtu_target(frame)
                expect = None
                if target is not None:
                    if target[0] == 0:
                        oracle.broadcast(target[1:-2])
                    elif target[0] == 9:
                        expect = oracle.reply(target[1:-2])
                n0 = emu.service.stats.frames
                ser.write(frame)
                wait_frames(emu, n0 + 1)  # any reply has been written by then
                got = ser.read(4096)
                what = f"RTU frame {k}: {frame.hex(' ')}"
                if expect is None:
                    assert got == b"", (what, got.hex(" "))
                    counts["silent"] += 1
                    continue
                assert crc_ok(got) and got[0] == 9, (what, got.hex(" "))
                check_reply(expect, got[1:-2], what)
                counts["answered"] += 1
                counts["exceptions"] += bool(got[1] & 0x80)
            assert emu.service.stats.frames == N_RTU
        with Robotiq3F.rtu(emu.rtu_path, timeout=0.5) as drv:
            driver_session_works(drv)
    # the fuzz reached every branch
    assert counts["answered"] > 600 and counts["silent"] > 100
    assert 200 < counts["exceptions"] < counts["answered"] - 200  # > 200 normal replies


def test_tcp_fuzz_no_crash_hang_or_wrong_reply():
    rng = np.random.default_rng(20240614)
    oracle = Oracle()
    counts = {"answered": 0, "silent": 0, "closed": 0, "exceptions": 0}
    with Emulator(tcp=("127.0.0.1", 0), activation_time=0.05) as emu:
        addr = emu.tcp_address
        sock = socket.create_connection(addr, timeout=3)
        try:
            for k in range(N_TCP):
                frame, tid, proto, length, pdu = gen_tcp(rng)
                what = f"TCP frame {k}: {frame.hex(' ')}"
                unit = frame[6]
                n0 = emu.service.stats.frames
                sock.sendall(frame)
                if proto != 0 or not 2 <= length <= 254:
                    sock.settimeout(3)
                    try:
                        assert sock.recv(4096) == b"", what
                    except ConnectionResetError:
                        pass
                    sock.close()
                    sock = socket.create_connection(addr, timeout=3)
                    counts["closed"] += 1
                    continue
                wait_frames(emu, n0 + 1)
                if unit not in (9, 0, 255):
                    sock.setblocking(False)
                    with pytest.raises(BlockingIOError):
                        sock.recv(4096)
                    sock.setblocking(True)
                    counts["silent"] += 1
                    continue
                expect = oracle.reply(pdu)
                sock.settimeout(3)
                head = sock.recv(7, socket.MSG_WAITALL)
                rtid, rproto, rlen, runit = struct.unpack(">HHHB", head)
                body = sock.recv(rlen - 1, socket.MSG_WAITALL)
                assert (rtid, rproto, runit) == (tid, 0, unit) and rlen == len(body) + 1, what
                check_reply(expect, body, what)
                counts["answered"] += 1
                counts["exceptions"] += bool(body[0] & 0x80)
        finally:
            sock.close()
        with Robotiq3F.tcp(*addr, timeout=0.5) as drv:
            driver_session_works(drv)
    assert counts["answered"] > 800 and counts["silent"] > 50 and counts["closed"] > 10
    assert 200 < counts["exceptions"] < counts["answered"] - 200  # > 200 normal replies
