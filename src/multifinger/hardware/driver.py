"""Modbus RTU / TCP driver for the Robotiq 3-Finger Adaptive Gripper.

The links (own RTU and TCP framing, or pymodbus) are in :mod:`.transport`; the register map
in :mod:`.registers`; the velocity-to-request mapping in :mod:`.bytemap`.  See
``docs/hardware.md`` for the reasoning and the register map.

>>> g = Robotiq3F.rtu("/dev/ttyUSB0"); g.activate(); g.set_individual(True, True)
>>> st = g.command_velocity(np.array([0.2, 0.2, 0.2, 0.0]), h=0.01)
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from ..errors import ModbusError, MultifingerError
from . import registers as R
from .bytemap import (
    RESYNC_TOL,
    bytes_to_theta,
    rate_to_speed_byte,
    theta_to_bytes,
    velocity_request,
)
from .modbus import check_byte
from .registers import Command, Status

# the links, re-exported: ``driver.RtuTransport`` etc. keep working
from .transport import LinkStats as LinkStats
from .transport import PymodbusTcpTransport as PymodbusTcpTransport
from .transport import RtuTransport as RtuTransport
from .transport import TcpTransport as TcpTransport
from .transport import Transport

__all__ = ["GripperFault", "LinkStats", "ModbusError", "PymodbusTcpTransport", "Robotiq3F",
           "RtuTransport", "TcpTransport"]

log = logging.getLogger("multifinger.hardware")


class GripperFault(MultifingerError, RuntimeError):
    """The gripper reported a fault code or lost its activation."""

    def __init__(self, code: int, message: str = ""):
        self.code = int(code)
        self.name = R.fault_name(code) if code else "not_activated"
        super().__init__(message or f"gripper fault {R.fault_description(code)}")


# --------------------------------------------------------------------------- driver
class Robotiq3F:
    """High-level gripper driver.  Motor order [A, B, C, S]; angles in rad, speeds rad/s."""

    def __init__(self, transport: Transport, *, out_base: int = R.RTU_OUTPUT_BASE,
                 in_base: int = R.RTU_INPUT_BASE, read_fc: int = R.FC_READ_HOLDING,
                 fc23: bool = False, retries: int = 2, force: int = 0,
                 resync_tol: float = RESYNC_TOL):
        if read_fc not in (R.FC_READ_HOLDING, R.FC_READ_INPUT):
            raise ValueError(f"read function code must be 3 or 4, got {read_fc}")
        if retries < 0:
            raise ValueError(f"retries must be >= 0, got {retries}")
        self.t = transport
        self.out_base, self.in_base, self.read_fc = out_base, in_base, read_fc
        self.fc23 = bool(fc23)
        self.retries = int(retries)
        self.force = check_byte(force, "force request")
        self.resync_tol = float(resync_tol)
        if not self.resync_tol >= 0:
            raise ValueError(f"resync_tol must be >= 0 rad, got {resync_tol!r}")
        self.cmd = Command()
        self.last_status: Status | None = None
        self._theta_ref: np.ndarray | None = None

    # -- constructors
    @classmethod
    def rtu(cls, port: str, *, baud: int = R.DEFAULT_BAUD, slave: int = R.DEFAULT_SLAVE,
            timeout: float = 0.15, late_guard: float = 0.25, **kw: Any) -> Robotiq3F:
        """Modbus RTU on serial ``port`` (8N1; ``kw`` go to the constructor)."""
        return cls(RtuTransport(port, baud=baud, slave=slave, timeout=timeout,
                                late_guard=late_guard), **kw)

    @classmethod
    def tcp(cls, host: str, port: int = 502, *, unit: int = R.DEFAULT_SLAVE,
            base0: bool = False, timeout: float = 0.15, backend: str = "builtin",
            **kw: Any) -> Robotiq3F:
        """Modbus TCP; ``backend="pymodbus"`` uses pymodbus' client for the transport."""
        if base0:
            kw.setdefault("out_base", 0)
            kw.setdefault("in_base", 0)
            kw.setdefault("read_fc", R.FC_READ_INPUT)
        t: Transport
        if backend == "builtin":
            t = TcpTransport(host, port, unit=unit, timeout=timeout)
        elif backend == "pymodbus":
            t = PymodbusTcpTransport(host, port, unit=unit, timeout=timeout)
        else:
            raise ValueError(f"TCP backend must be 'builtin' or 'pymodbus', got {backend!r}")
        return cls(t, **kw)

    @property
    def force_bytes(self) -> R.Quad:
        """rFRA, rFRB, rFRC, rFRS the gripper holds: the last command written (queued for
        the next FC23 transaction in FC23 mode); what :func:`..force_model.estimate_force`
        takes with gCU* and gDT* (docs/force.md §1)."""
        return self.cmd.force

    @property
    def stats(self) -> LinkStats:
        """The link's counters."""
        return self.t.stats

    # -- transactions
    def _transact(self, pdu: bytes) -> bytes:
        reply_len = R.expected_reply_pdu_length(pdu)
        last: ModbusError | None = None
        for attempt in range(self.retries + 1):
            self.stats.transactions += 1
            if attempt:
                self.stats.retries += 1
            try:
                return self.t.exchange(pdu, reply_len)
            except ModbusError as exc:
                self.stats.count(exc.kind)
                log.warning("Modbus FC%02d attempt %d/%d: %s", pdu[0], attempt + 1,
                            self.retries + 1, exc)
                last = exc
                if exc.kind == "exception":
                    break
        assert last is not None  # the loop ran at least once
        raise ModbusError(last.kind, f"{last} (after {self.retries + 1} attempts)")

    def write(self, cmd: Command, n: int = R.N_REGISTERS) -> None:
        """FC16: write the first ``n`` output registers (all 8 by default)."""
        if not 1 <= n <= R.N_REGISTERS:
            raise ValueError(f"register count must be 1..8, got {n}")
        self._transact(R.pdu_write_multiple(self.out_base, cmd.to_registers()[:n]))
        keep = self.cmd.to_registers()
        self.cmd = Command.from_registers(cmd.to_registers()[:n] + keep[n:])

    def read_status(self, n: int = R.N_REGISTERS) -> Status:
        """FC03/FC04: read ``n`` status registers."""
        reply = self._transact(R.pdu_read(self.read_fc, self.in_base, n))
        st = Status.from_bytes(reply[2:], time.perf_counter())
        if n == R.N_REGISTERS:  # a short read has no positions: keep the last full one
            self.last_status = st
        return st

    status = read_status

    def exchange(self, cmd: Command) -> Status:
        """Write ``cmd`` and read the status: one FC23 transaction if enabled, else FC16 +
        FC03/FC04."""
        if not self.fc23:
            self.write(cmd)
            return self.read_status()
        reply = self._transact(R.pdu_read_write(self.in_base, R.N_REGISTERS, self.out_base,
                                                cmd.to_registers()))
        self.cmd = cmd
        st = Status.from_bytes(reply[2:], time.perf_counter())
        self.last_status = st
        return st

    def probe_fc23(self) -> bool:
        """Try one FC23 (rewriting the current outputs); enable FC23 if the device accepts it,
        disable it if it answers with an exception.  Returns the new setting."""
        try:
            reply = self._transact(R.pdu_read_write(self.in_base, R.N_REGISTERS, self.out_base,
                                                    self.cmd.to_registers()))
        except ModbusError as exc:
            if exc.kind != "exception":
                raise
            self.fc23 = False
            return False
        self.last_status = Status.from_bytes(reply[2:], time.perf_counter())
        self.fc23 = True
        return True

    # -- high-level actions
    def _wait(self, pred: Callable[[Status], bool], timeout: float, what: str, poll: float = 0.01) -> Status:
        t_end = time.monotonic() + timeout
        while True:
            st = self.read_status()
            if pred(st):
                return st
            if time.monotonic() > t_end:
                raise TimeoutError(f"{what} not done within {timeout} s "
                                   f"(gACT={st.gACT} gIMC={st.gIMC} gFLT=0x{st.gFLT:02X})")
            time.sleep(poll)

    def reset(self, timeout: float = 2.0) -> Status:
        """Clear rACT (resets the gripper and its fault status); wait for gACT = 0."""
        self.write(Command(rMOD=self.cmd.rMOD, rICF=self.cmd.rICF, rICS=self.cmd.rICS))
        self._theta_ref = None
        return self._wait(lambda s: s.gACT == 0 and s.gIMC == 0, timeout, "reset")

    def activate(self, timeout: float = 10.0, *, reset_first: bool | None = None) -> Status:
        """Set rACT and poll gIMC until activation is complete (gIMC = 3).  A gripper that
        shows a fault or a lost activation is reset first."""
        st = self.read_status()
        if st.activated and st.gFLT == 0 and self.cmd.rACT and not reset_first:
            return st
        if reset_first or st.gFLT or st.gACT or self.cmd.rACT:
            self.reset()
        # as in the manual: 3 registers, action request rACT = 1 (rGTO = 0)
        self.write(self.cmd.with_(rACT=1, rGTO=0, rATR=0), n=3)
        st = self._wait(lambda s: s.activated or R.is_major_fault(s.gFLT), timeout,
                        "activation")
        if not st.activated:
            raise GripperFault(st.gFLT)
        self._theta_ref = None
        return st

    def reactivate(self, timeout: float = 10.0) -> Status:
        """Reset and activate again (the way out of a fault or a loss of activation)."""
        return self.activate(timeout, reset_first=True)

    def set_mode(self, mode: int | str, timeout: float = 5.0) -> Status:
        """Grasping mode: 0/"basic", 1/"pinch", 2/"wide", 3/"scissor"; waits for gIMC = 3."""
        if isinstance(mode, str):
            names = {v: k for k, v in R.MODE_NAMES.items()}
            if mode not in names:
                raise ValueError(f"grasping mode must be one of {list(names)}, got {mode!r}")
            mode = names[mode]
        if mode not in R.MODE_NAMES:
            raise ValueError(f"grasping mode must be 0..3, got {mode!r}")
        self.write(self.cmd.with_(rMOD=mode, rGTO=0))
        time.sleep(0.005)
        return self._wait(lambda s: s.gIMC == R.IMC_READY and s.gMOD == mode, timeout,
                          "mode change")

    def set_individual(self, fingers: bool = True, scissor: bool = True) -> None:
        """rICF / rICS: individual control of fingers A, B, C and of the scissor axis."""
        self.write(self.cmd.with_(rICF=int(bool(fingers)), rICS=int(bool(scissor))))

    def goto_bytes(self, position: Sequence[int], speed: Sequence[int],
                   force: Sequence[int] | None = None) -> None:
        """rGTO = 1 with position/speed(/force) bytes [A, B, C, S]."""
        pos = _request_bytes(position, "position")
        spd = _request_bytes(speed, "speed")
        frc = self.cmd.force if force is None else _request_bytes(force, "force")
        if force is None and not any(frc):
            frc = (self.force,) * 4
        self.write(self.cmd.with_(rGTO=1, position=pos, speed=spd, force=frc))

    def move_to(self, theta_a: ArrayLike, speed: float = 1.0, *, wait: bool = True,
                timeout: float = 10.0) -> Status:
        """Move to angles θ_a (rad) at ``speed`` rad/s (per-motor speed byte); optionally
        wait until the gripper reports the motion finished (gSTA != 0: all motors at their
        requests, or stopped on contact)."""
        target = theta_to_bytes(theta_a)
        sp = rate_to_speed_byte(np.full(4, float(speed)))
        self.goto_bytes(target.tolist(), sp.tolist())
        self._theta_ref = None
        if not wait:
            return self.read_status()

        def done(s: Status) -> bool:
            if s.gFLT:
                raise GripperFault(s.gFLT)
            return bool(s.gGTO and s.gSTA != R.STA_MOVING
                        and tuple(s.position_echo) == tuple(int(v) for v in target))
        time.sleep(0.01)
        return self._wait(done, timeout, "move")

    def velocity_command(self, u: ArrayLike, h: float, resync: Sequence[bool] | None = None) -> Command:
        """The command that realises motor velocity ``u`` (rad/s, [A, B, C, S]) over one
        period ``h`` (s): the requests of :func:`.bytemap.velocity_request` from the last
        measured θ (position bytes of the last full status read) and the driver's θ_ref,
        re-synchronised beyond ``resync_tol`` rad, and for the motors ``resync`` marks
        (e.g. fingers stalled on the object, docs/force.md §1) at once.  No I/O; advances θ_ref."""
        if self.last_status is not None:
            meas = self.last_status.theta_a
        elif self._theta_ref is not None:  # nothing measured yet: nothing to re-sync to
            meas = self._theta_ref
        else:
            meas = bytes_to_theta(self.cmd.position)
        ref = self._theta_ref
        if resync is not None and ref is not None:
            mask = np.asarray(resync, dtype=bool).reshape(-1)
            if mask.shape != (4,):
                raise ValueError(f"resync must mark the 4 motors [A, B, C, S], got {resync!r}")
            ref = np.where(mask, meas, ref)
        req = velocity_request(meas, ref, u, h, resync_tol=self.resync_tol)
        self._theta_ref = req.theta_ref
        force = self.cmd.force if any(self.cmd.force) else (self.force,) * 4
        return self.cmd.with_(rACT=1, rGTO=1, rICF=1, rICS=1, position=req.position,
                              speed=req.speed, force=R.quad(force))

    def command_velocity(self, u: ArrayLike, h: float) -> Status:
        """Send the velocity command for ``u`` over ``h`` and return the fresh status."""
        return self.exchange(self.velocity_command(u, h))

    def stop(self) -> None:
        """rGTO = 0: every motor holds where it is."""
        self.write(self.cmd.with_(rGTO=0))
        self._theta_ref = None

    def auto_release(self) -> None:
        """rATR = 1: slow opening to the mechanical limits (needs reset + activation after)."""
        self.write(self.cmd.with_(rATR=1))

    def close(self) -> None:
        """Close the link."""
        self.t.close()

    def __enter__(self) -> Robotiq3F:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _request_bytes(values: Sequence[Any], what: str) -> R.Quad:
    """Four request bytes [A, B, C, S], each checked (ValueError naming the motor)."""
    vals = list(values)
    if len(vals) != 4:
        raise ValueError(f"{what} request needs 4 bytes [A, B, C, S], got {len(vals)}")
    a, b, c, d = (check_byte(v, f"{what} request {m}") for v, m in zip(vals, R.MOTORS, strict=True))
    return a, b, c, d
