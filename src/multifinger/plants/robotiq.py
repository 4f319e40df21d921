"""Hardware plant: the Robotiq 3F gripper (or its emulator) behind the :class:`Plant` seam.

``read()`` keeps the loop period (sleep until the next tick; overruns counted), reads the
status and returns θ_a from the position bytes, with the grip estimate of gCU*, rFR* and
gDT* as ``Measurement.forces`` (:func:`~multifinger.hardware.force_model.sensed_forces`);
``command(u)`` turns motor velocities into position/speed requests (:meth:`Robotiq3F.velocity_command`).
In the grip-force mode (``grip=``, docs/force.md §1) each command also sets the force bytes
rFRA..C to the force model's inverse of the grip reference at the loop's time and asks the
three fingers ``press`` position bytes further closed than the velocity command, so that a
finger on the object stalls at that limit (the manual's stop rule).  With ``fc23=True`` the command
is held and sent at the next tick in the same FC23 transaction that reads the status (one
transaction per cycle, one period of actuation delay).  On a gripper fault, a loss of
activation or a communication failure the fingers are stopped and :class:`PlantError` is
raised naming the fault, unless ``recover=True`` and a reactivation succeeds.

>>> plant = open_plant("emulator", h=0.01, theta_a0=[0.3, 0.3, 0.3, 0.1])
>>> m = plant.read(); plant.command(np.zeros(4)); plant.close()
"""

from __future__ import annotations

import logging
import math
import time
from collections import deque
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, NoReturn

import numpy as np
from numpy.typing import ArrayLike

from ..errors import ModbusError, WatchdogError
from ..hardware import registers as R
from ..hardware.address import parse_hostport
from ..hardware.bytemap import THETA_MAX, THETA_MIN, check_vec4, theta_to_bytes
from ..hardware.driver import GripperFault, Robotiq3F
from ..hardware.force_model import DT_CONTACT_CLOSING, force_byte, sensed_forces
from ..hardware.registers import Command
from .base import Measurement, PlantError

if TYPE_CHECKING:  # the emulator is imported only where one is started (_start_emulator)
    from ..hardware.emulator import ContactFn, Emulator
    from ..model.hand import HandModel

log = logging.getLogger("multifinger.hardware")

#: position bytes the grip-force mode closes the fingers' requests beyond the velocity
#: command's, so a finger on the object stalls at its force limit (docs/force.md §1)
PRESS = 4


class Watchdog:
    """Stops a hardware run whose link keeps failing or whose loop keeps losing periods.

    Over the last ``window`` control cycles it counts failed Modbus attempts (every timeout,
    bad CRC, bad or stale reply, also one that a retry then made good) and lost periods (a
    cycle that starts k·h late, k >= 1, has lost k whole periods of the grid).
    ``failures`` failed attempts, or ``overruns`` lost periods, within the window trip it;
    0 switches that check off.  With every second reply dropped the default trips within 5
    cycles; the default 300 lost periods in 20 cycles (the loop at < 1/16 of its rate) is
    beyond what a host with both cores busy costs the loop (docs/hardware.md).
    """

    def __init__(self, failures: int = 5, overruns: int = 300, window: int = 20):
        for name, v, lo in (("failures", failures, 0), ("overruns", overruns, 0),
                            ("window", window, 1)):
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < lo:
                raise ValueError(f"watchdog {name} must be an integer >= {lo}, got {v!r}")
        self.failures, self.overruns, self.window = int(failures), int(overruns), int(window)
        self._failed: deque[int] = deque(maxlen=self.window)  # failed attempts per cycle
        self._lost: deque[int] = deque(maxlen=self.window)  # whole periods lost per cycle
        self.failed_total = 0
        self.lost_total = 0

    def cycle(self, lost: int = 0) -> str | None:
        """A new control cycle starts, having lost ``lost`` whole periods; the trip reason
        or None."""
        if lost < 0:
            raise ValueError(f"lost periods must be >= 0, got {lost!r}")
        self._failed.append(0)
        self._lost.append(int(lost))
        self.lost_total += int(lost)
        return self.verdict()

    def failed(self, n: int) -> str | None:
        """``n`` failed Modbus attempts in the current cycle; the trip reason or None."""
        if n > 0:
            if not self._failed:
                self.cycle()
            self._failed[-1] += int(n)
            self.failed_total += int(n)
        return self.verdict()

    def verdict(self) -> str | None:
        """One line naming what tripped, or None."""
        nf, nl = sum(self._failed), sum(self._lost)
        if self.failures and nf >= self.failures:
            return (f"{nf} failed Modbus transactions within the last "
                    f"{_span(self._failed)} cycles (limit {self.failures} in {self.window})")
        if self.overruns and nl >= self.overruns:
            return (f"the loop lost {nl} periods within the last {_span(self._lost)} cycles "
                    f"(limit {self.overruns} in {self.window})")
        return None


def _span(counts: deque[int]) -> int:
    """Cycles from the oldest one with a nonzero count to the newest."""
    for i, c in enumerate(counts):
        if c:
            return len(counts) - i
    return 0


class RobotiqPlant:
    """A :class:`~multifinger.plants.base.Plant` over a :class:`Robotiq3F` driver.

    ``hand``: the hand model the control loop evaluates (``plant.hand``; the runner passes
    the experiment's).  ``emulator``: an emulator this plant owns and closes with itself
    (``open_plant("emulator", ...)`` passes the one it started).  ``watchdog``: the
    :class:`Watchdog` (default ``Watchdog()``; ``None`` switches it off).  ``grip``: the
    grip-force mode (docs/force.md §1): a function of the loop's time t (s from the first
    reading) giving the normal force (N) asked of fingers A, B, C; every command then writes
    rFRA..C = ``force_byte(grip(t))`` and closes the fingers' requests ``press`` position bytes
    beyond the velocity command's (individual finger control, rICF = 1, takes three bytes);
    with ``hold_stalled`` (default True) a finger reporting gDT = 2 commands from where it
    stands (:meth:`Robotiq3F.velocity_command` ``resync``).
    """

    def __init__(self, driver: Robotiq3F, h: float, *, hand: HandModel | None = None,
                 emulator: Emulator | None = None, recover: bool = False,
                 max_recoveries: int = 3, overrun_tol: float = 0.2,
                 on_close: Callable[[], None] | None = None,
                 watchdog: Watchdog | None | str = "default",
                 grip: Callable[[float], ArrayLike] | None = None, press: int = 0):
        h = float(h)
        if not (math.isfinite(h) and h > 0):
            raise ValueError(f"sampling period h must be a positive number of seconds, got {h!r}")
        self.driver = driver
        self.h = h
        self.hand = hand
        self.emulator = emulator
        self.recover = bool(recover)
        self.max_recoveries = int(max_recoveries)
        self.overrun_tol = float(overrun_tol)
        self._on_close = on_close
        self.overruns = 0
        self.lost_periods = 0  # whole periods of the time grid lost by late cycles
        self.recoveries = 0
        self.cycles = 0
        self.events: list[tuple[float, str, str]] = []  # (t, kind, message): the kept log
        self._t0 = time.perf_counter()
        self._next: float | None = None
        self._pending: Command | None = None  # command held for the next FC23 transaction
        self._closed = False
        self._last_cycle = float("nan")
        self._t_prev: float | None = None
        self.watchdog: Watchdog | None
        if isinstance(watchdog, Watchdog) or watchdog is None:
            self.watchdog = watchdog
        elif watchdog == "default":
            self.watchdog = Watchdog()
        else:
            raise ValueError(f"watchdog must be a Watchdog or None, got {watchdog!r}")
        self._errors_seen = self._link_errors()
        if isinstance(press, bool) or not isinstance(press, (int, np.integer)) or not 0 <= press <= 255:
            raise ValueError(f"press must be a number of position bytes in 0..255, got {press!r}")
        self.grip = grip
        self.press = int(press)
        self.hold_stalled = True
        self._t_first: float | None = None  # the first reading's t: the loop's time origin

    # -- helpers
    def _now(self) -> float:
        return time.perf_counter() - self._t0

    def _event(self, kind: str, msg: str) -> None:
        self.events.append((self._now(), kind, msg))
        log.warning("robotiq plant: %s: %s", kind, msg)

    def _safe_stop(self) -> None:
        try:
            self.driver.stop()
        except Exception as exc:  # the link itself may be the problem
            self._event("stop_failed", str(exc))

    def _fail(self, kind: str, msg: str) -> NoReturn:
        self._event(kind, msg)
        self._safe_stop()
        raise PlantError(f"Robotiq gripper {kind}: {msg}; fingers stopped")

    def _link_errors(self) -> int:
        return sum(self.driver.stats.errors.values()) if self.driver is not None else 0

    def _watch(self, lost: int | None = None) -> None:
        """Feed the watchdog (a new cycle if ``lost`` is given, and the link's failed
        attempts since the last call); on a trip stop the fingers and raise WatchdogError."""
        if self.watchdog is None:
            return
        reason = self.watchdog.cycle(lost) if lost is not None else None
        errors = self._link_errors()
        new, self._errors_seen = errors - self._errors_seen, errors
        reason = reason or self.watchdog.failed(new)
        if reason:
            self._event("watchdog", reason)
            self._safe_stop()
            raise WatchdogError(f"Robotiq gripper watchdog: {reason}; fingers stopped", reason)

    def _check(self, st: R.Status) -> bool:
        """True if the status is healthy; else recover (returns False) or raise."""
        if st.gFLT == 0 and st.activated:
            return True
        if st.gFLT and not (st.gACT == 0 and self.driver.cmd.rACT):
            kind, msg = R.fault_name(st.gFLT), f"fault {R.fault_description(st.gFLT)}"
        else:  # gACT = 0 although rACT = 1 was written: the gripper lost its activation
            kind = "activation_lost"
            msg = f"activation lost (gACT={st.gACT}, gIMC={st.gIMC}"
            msg += f"; gFLT {R.fault_description(st.gFLT)})" if st.gFLT else ")"
        if self.recover and self.recoveries < self.max_recoveries:
            self._event(kind, msg + "; reactivating")
            try:
                self.driver.reactivate()
                self.driver.set_individual(True, True)
            except (ModbusError, GripperFault, TimeoutError) as exc:
                self._fail(kind, f"{msg}; reactivation failed: {exc}")
            self.recoveries += 1
            self._next = None
            return False
        self._fail(kind, msg)

    def _wait_tick(self) -> tuple[float, int]:
        """Sleep until the next tick of the time grid; returns the tick (perf_counter s) and
        the whole periods this cycle lost (it started that many periods late)."""
        now = time.perf_counter()
        if self._next is None:
            self._next = now
            return now, 0
        tick = self._next
        late = now - tick
        if late > self.overrun_tol * self.h:
            self.overruns += 1
            lost = max(1, int(late // self.h)) if late > self.h else 0
            if lost:  # a whole period lost: re-anchor, no burst of catch-up cycles
                self._next = now
                self.lost_periods += lost
            return self._next, lost  # else run now and stay on the original time grid
        while True:
            d = tick - time.perf_counter()
            if d <= 0:
                break
            time.sleep(d)
        return tick, 0

    # -- Plant protocol
    def read(self) -> Measurement:
        """Wait for the next tick, read the status; θ_a from the position bytes (§4.1), the
        grip forces estimated from the currents and force bytes (docs/force.md §1)."""
        if self._closed:
            raise PlantError("Robotiq plant is closed")
        tick, lost = self._wait_tick()
        self._next = tick + self.h
        self._watch(lost)
        t_io = time.perf_counter()
        for _ in range(self.max_recoveries + 1):
            try:
                if self._pending is not None and self.driver.fc23:
                    st = self.driver.exchange(self._pending)
                else:
                    st = self.driver.read_status()
            except ModbusError as exc:
                self._fail(f"communication {exc.kind}", str(exc))
            if self._check(st):
                break
        else:
            self._fail("fault", "gripper kept faulting after reactivation")
        self._watch()
        t = st.t - self._t0
        if self._t_prev is not None:
            self._last_cycle = t - self._t_prev
        self._t_prev = t
        if self._t_first is None:
            self._t_first = t
        self.cycles += 1
        d = self.driver.stats
        truth = {
            "overruns": self.overruns,
            "cycle_s": self._last_cycle,
            "late_s": max(0.0, t_io - tick),  # how late this cycle started
            "io_s": st.t - t_io,  # duration of the status transaction
            "position_bytes": st.position,
            "position_request_echo": st.position_echo,
            "contact": st.contact,
            "current_mA": st.current_mA,
            "object_status": st.object_status,
            "gSTA": st.gSTA,
            "recoveries": self.recoveries,
            "comm_errors": dict(d.errors),
            "retries": d.retries,
            "stale_discarded": d.stale_discarded,
        }
        if self.grip is not None:  # the force bytes the grip-force mode holds (logged)
            truth.update({f"rFR_{k}": int(b) for k, b in zip("ABC", self.driver.force_bytes[:3], strict=True)})
        # the grip estimate from gCUA..C, rFRA..C and gDTA..C (docs/force.md §1)
        forces = sensed_forces(st.current[:3], self.driver.force_bytes[:3], st.object_status[:3])
        return Measurement(t=t, theta_a=st.theta_a, truth=truth, forces=forces)

    def command(self, u: np.ndarray) -> None:
        """Send the driver's velocity command for ``u`` (held for the next FC23 if enabled)."""
        if self._closed:
            raise PlantError("Robotiq plant is closed")
        if self.grip is None:
            cmd = self.driver.velocity_command(u, self.h)  # ValueError on bad u
        else:  # a finger stalled on the object commands from where it stands (§1)
            last = self.driver.last_status
            stalled = ([d == DT_CONTACT_CLOSING for d in last.object_status[:3]] + [False]
                       if last is not None and self.hold_stalled else None)
            cmd = self.grip_command(self.driver.velocity_command(u, self.h, resync=stalled))
        if self.driver.fc23:
            self._pending = cmd
            self.driver.cmd = cmd
            return
        try:
            self.driver.write(cmd)
        except ModbusError as exc:
            self._fail(f"communication {exc.kind}", str(exc))
        self._watch()

    def grip_bytes(self, t: float) -> np.ndarray:
        """rFRA..C (3,) of the grip reference at loop time ``t``: the smallest bytes whose force
        limit reaches each finger's reference normal force (force model's inverse, §1)."""
        assert self.grip is not None
        F = np.asarray(self.grip(float(t)), dtype=float).reshape(-1)
        if F.shape != (3,):
            raise ValueError(f"grip reference must give 3 forces (N, fingers A, B, C), got {F}")
        return force_byte(F)

    def grip_command(self, cmd: Command) -> Command:
        """``cmd`` with the grip-force mode's force bytes (:meth:`grip_bytes` at the time of the
        last reading) and the fingers' position requests ``press`` bytes further closed."""
        t = 0.0 if self._t_prev is None or self._t_first is None else self._t_prev - self._t_first
        frc = self.grip_bytes(t)
        pos = list(cmd.position)
        for k in range(3):
            pos[k] = min(255, int(pos[k]) + self.press)
        force = (int(frc[0]), int(frc[1]), int(frc[2]), int(cmd.force[3]))
        return cmd.with_(position=R.quad(pos), force=R.quad(force))

    def squeeze(self, theta_a: ArrayLike, timeout: float = 5.0) -> R.Status:
        """Grip-force mode's grasp: from θ_a (on the object) close the fingers ``press`` bytes
        further at the grip reference's t = 0 bytes and wait (at most ``timeout`` s) until
        all three report gDT = 2, stopped by a contact while closing."""
        frc = self.grip_bytes(0.0)
        pos = theta_to_bytes(theta_a)
        pos[:3] = np.minimum(255, pos[:3] + self.press)
        force = [int(frc[0]), int(frc[1]), int(frc[2]), int(self.driver.cmd.force[3])]
        self.driver.goto_bytes(pos.tolist(), [0] * 4, force=force)
        t_end = time.monotonic() + timeout
        while True:
            st = self.driver.read_status()
            if all(d == DT_CONTACT_CLOSING for d in st.object_status[:3]):
                return st
            if time.monotonic() > t_end:
                self._event("squeeze", f"not every finger stalled within {timeout:g} s "
                            f"(gDT {tuple(st.object_status[:3])})")
                return st
            time.sleep(0.01)

    def metrics(self) -> dict[str, Any]:
        """Loop and link figures for the run summary."""
        d = self.driver.stats
        return {"plant_cycles": self.cycles, "plant_overruns": self.overruns,
                "plant_lost_periods": self.lost_periods, "plant_recoveries": self.recoveries, "link_retries": d.retries,
                "link_errors": dict(d.errors), "link_stale_discarded": d.stale_discarded,
                "link_bytes": d.bytes_in + d.bytes_out}

    def stop(self) -> None:
        """Hold every motor where it is (rGTO = 0)."""
        self._pending = None
        self._safe_stop()

    def close(self) -> None:
        """Stop the fingers, close the link, then the owned emulator (if any)."""
        if self._closed:
            return
        self._closed = True
        self._pending = None
        self._safe_stop()
        try:
            self.driver.close()
        finally:
            try:
                if self.emulator is not None:
                    self.emulator.close()
            finally:
                if self._on_close is not None:
                    self._on_close()

    def __enter__(self) -> RobotiqPlant:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def open_plant(kind: str, *, h: float, theta_a0: ArrayLike | None = None,
               hand: HandModel | None = None, **options: Any) -> RobotiqPlant:
    """Open a hardware plant, activate the gripper (individual control of fingers and
    scissor) and, if ``theta_a0`` is given, move there before returning.

    ``kind="emulator"``: starts an in-process emulator and tears it down on close.  Options:
    ``transport`` ("rtu" on a pty, default, or "tcp" on 127.0.0.1), ``baud`` (simulated
    wire speed, default 115200; None = none), ``activation_time`` (s), ``object`` (contact
    model: ``(center, radius)`` sphere in the palm frame, ``{"bytes": (a, b, c)}`` or a
    callable), ``fault`` (list of ``(kind, kwargs)`` to inject after opening), ``actuator``
    (the emulated motors' model, :mod:`multifinger.hardware.actuator`: a preset name, e.g.
    ``"robotiq3f-identified"`` for the real gripper's response, or its parameters).

    ``kind="robotiq"``: ``port="/dev/ttyUSB0"`` (RTU, ``baud``, ``slave``) or
    ``tcp="HOST[:PORT]"`` (``unit``, ``base0``, ``backend="builtin"|"pymodbus"``).

    Common: ``fc23`` (True/False/"auto": one read/write transaction per cycle; "auto" probes
    the device once), ``read_fc`` (3 or 4: the function code that reads the status; 4 is
    the manual's Modbus TCP example, FC04 at 0x07D0), ``recover`` (reactivate on a
    fault instead of raising), ``timeout`` (s per try), ``retries``, ``move_speed`` (rad/s
    for the move to theta_a0), ``force`` (force byte, default 0), ``resync_tol`` (rad, the
    driver's velocity-integrator re-sync tolerance; 0 = each request θ_measured + u·h),
    ``watchdog_failures``, ``watchdog_overruns``, ``watchdog_window`` (the :class:`Watchdog`;
    defaults 5, 300, 20; 0 switches a check off) or ``watchdog=None`` (no watchdog),
    ``grip`` and ``press`` (the grip-force mode, :class:`RobotiqPlant`; ``press`` default 4
    bytes with ``grip``; after the move to ``theta_a0`` the fingers squeeze, :meth:`RobotiqPlant.squeeze`).
    ``hand``: the hand model
    the plant exposes as ``plant.hand``.
    """
    opts = dict(options)
    fc23 = opts.pop("fc23", False)
    if fc23 not in (True, False, "auto"):
        raise ValueError(f"fc23 must be True, False or 'auto', got {fc23!r}")
    probe = fc23 == "auto"
    recover = bool(opts.pop("recover", False))
    timeout = float(opts.pop("timeout", 0.15))
    move_speed = float(opts.pop("move_speed", 1.0))
    drv_kw: dict[str, Any] = dict(fc23=bool(fc23) and not probe,
                                  retries=int(opts.pop("retries", 2)),
                                  force=int(opts.pop("force", 0)))
    if "resync_tol" in opts:
        drv_kw["resync_tol"] = float(opts.pop("resync_tol"))
    if "read_fc" in opts:
        read_fc = opts.pop("read_fc")
        if read_fc not in (R.FC_READ_HOLDING, R.FC_READ_INPUT) or isinstance(read_fc, bool):
            raise ValueError(f"read_fc must be 3 (read holding registers) or 4 (read input "
                             f"registers), got {read_fc!r}")
        drv_kw["read_fc"] = int(read_fc)
    watchdog = _watchdog(opts)
    grip = opts.pop("grip", None)
    if grip is not None and not callable(grip):
        raise ValueError(f"grip must be a function of t giving 3 forces (N), got {grip!r}")
    press = opts.pop("press", PRESS if grip is not None else 0)
    th0 = None
    if theta_a0 is not None:
        th0 = check_vec4(theta_a0, "theta_a0")
        if np.any(th0 < THETA_MIN - 1e-9) or np.any(th0 > THETA_MAX + 1e-9):
            raise ValueError(f"theta_a0 outside the reachable range "
                             f"[{THETA_MIN}, {THETA_MAX}] rad: {th0}")
    emu: Emulator | None = None
    faults: list[tuple[str, dict[str, Any]]] = []
    if kind == "emulator":
        emu, drv, faults = _start_emulator(opts, timeout, drv_kw)
    elif kind == "robotiq":
        drv = _connect_gripper(opts, timeout, drv_kw)
    else:
        raise ValueError(f"plant kind must be 'emulator' or 'robotiq', got {kind!r}")
    try:
        plant = RobotiqPlant(drv, h, hand=hand, emulator=emu, recover=recover, watchdog=watchdog,
                             grip=grip, press=press)
    except ValueError:
        drv.close()
        if emu is not None:
            emu.close()
        raise
    try:
        drv.activate()
        drv.set_individual(True, True)
        if probe:
            drv.probe_fc23()
        if th0 is not None:
            drv.move_to(th0, speed=move_speed)
            if grip is not None:
                plant.squeeze(th0)
        drv.read_status()
        if emu is not None:
            for fkind, fkw in faults:
                emu.inject(fkind, **fkw)
    except Exception as exc:
        plant.close()
        if isinstance(exc, (ModbusError, GripperFault, TimeoutError)):
            raise PlantError(f"Robotiq gripper could not be prepared: {exc}") from exc
        raise
    return plant


def _watchdog(opts: dict[str, Any]) -> Watchdog | None:
    """The watchdog the ``watchdog*`` options ask for (popped from ``opts``)."""
    given = opts.pop("watchdog", True)
    kw = {k: opts.pop(f"watchdog_{k}") for k in ("failures", "overruns", "window")
          if f"watchdog_{k}" in opts}
    if isinstance(given, Watchdog) or given is None or given is False:
        if kw:
            raise ValueError(f"watchdog={given!r} conflicts with watchdog_{next(iter(kw))}")
        return given or None
    if given is not True:
        raise ValueError(f"watchdog must be a Watchdog, True or None, got {given!r}")
    return Watchdog(**kw)


def _unknown(opts: dict[str, Any]) -> None:
    if opts:
        raise ValueError(f"unknown plant options: {sorted(opts)}")


def _connect_gripper(opts: dict[str, Any], timeout: float, drv_kw: dict[str, Any]) -> Robotiq3F:
    """The driver of a real gripper: ``port=`` (RTU) or ``tcp="HOST[:PORT]"``."""
    port, tcp = opts.pop("port", None), opts.pop("tcp", None)
    if (port is None) == (tcp is None):
        raise ValueError("robotiq plant needs exactly one of port='/dev/ttyUSB0' or "
                         "tcp='HOST[:PORT]'")
    baud = int(opts.pop("baud", R.DEFAULT_BAUD))
    unit = int(opts.pop("slave", opts.pop("unit", R.DEFAULT_SLAVE)))
    base0 = bool(opts.pop("base0", False))
    backend = str(opts.pop("backend", "builtin"))
    _unknown(opts)
    try:
        if port is not None:
            return Robotiq3F.rtu(str(port), baud=baud, slave=unit, timeout=timeout, **drv_kw)
        host, p = parse_hostport(tcp, default_port=502)
        return Robotiq3F.tcp(host, p, unit=unit, base0=base0, timeout=timeout,
                             backend=backend, **drv_kw)
    except (OSError, ValueError) as exc:  # serial.SerialException is an OSError
        where = port if port is not None else tcp
        raise PlantError(f"cannot open the Robotiq gripper at {where}: {exc}") from exc


def _start_emulator(opts: dict[str, Any], timeout: float, drv_kw: dict[str, Any]
                    ) -> tuple[Emulator, Robotiq3F, list[tuple[str, dict[str, Any]]]]:
    """``--plant emulator``: start an in-process emulator and connect a driver to it; the
    only place the plant imports the emulator.  Returns (emulator, driver, faults to
    inject once the gripper is prepared)."""
    from ..hardware.emulator import Emulator, contact_at_bytes, sphere_contact

    transport = opts.pop("transport", "rtu")
    if transport not in ("rtu", "tcp"):
        raise ValueError(f"emulator transport must be 'rtu' or 'tcp', got {transport!r}")
    baud = opts.pop("baud", R.DEFAULT_BAUD)
    activation_time = float(opts.pop("activation_time", 0.3))
    obj = opts.pop("object", None)  # the contact model: see open_plant
    contact: ContactFn | None
    if obj is None or callable(obj):
        contact = obj
    elif isinstance(obj, dict):
        contact = (contact_at_bytes(obj["bytes"]) if "bytes" in obj
                   else sphere_contact(obj["center"], obj["radius"]))
    else:
        center, radius = obj
        contact = sphere_contact(center, radius)
    late_delay = float(opts.pop("late_delay", 0.25))
    faults = list(opts.pop("fault", []))
    backend = str(opts.pop("backend", "builtin")) if transport == "tcp" else None
    actuator = opts.pop("actuator", None)
    _unknown(opts)
    emu = Emulator(rtu=transport == "rtu", tcp=("127.0.0.1", 0) if transport == "tcp" else None,
                   baud=baud if transport == "rtu" else None, activation_time=activation_time,
                   contact=contact, late_delay=late_delay, actuator=actuator).start()
    try:
        if emu.rtu_path is not None:
            drv = Robotiq3F.rtu(emu.rtu_path, baud=baud or R.DEFAULT_BAUD, timeout=timeout,
                                **drv_kw)
        else:
            assert emu.tcp_address is not None and backend is not None
            host, port = emu.tcp_address
            drv = Robotiq3F.tcp(host, port, timeout=timeout, backend=backend, **drv_kw)
    except Exception:
        emu.close()
        raise
    return emu, drv, faults
