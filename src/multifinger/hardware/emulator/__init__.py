"""A Robotiq 3-Finger gripper emulator speaking Modbus RTU (on a pseudo-terminal pair) and
Modbus TCP (loopback only unless ``allow_remote=True``), with the register map of
:mod:`..registers`.

What it models: activation (gIMC 1 -> 3), grasping-mode change (gIMC 2), rGTO semantics,
individual control of fingers / scissor (rICF / rICS), each motor moving toward its position
request at the speed of its speed byte (thesis §4.1 conversions), quantised position bytes,
object contact (fingers stop, gDT* = contact), currents, fault codes, automatic release and
loss of activation.  It can simulate the RTU line timing at a baud rate (10 bits per
character, 3.5-character silence after every frame, :func:`rtu_bus_time`) and inject
communication faults (dropped, late, bad-CRC replies).  Usage::

    multifinger emulator --rtu                 # prints the client-side pty path first
    multifinger emulator --tcp 127.0.0.1:5020  # Modbus TCP, RTU addresses, unit 9

Modules: :mod:`.gripper` (state machine and motion), :mod:`.contact` (contact models),
:mod:`.service` (request PDU -> reply PDU, fault injection), :mod:`.servers` (RTU on a pty,
TCP on loopback), :mod:`.device` (:class:`Emulator`, all of it together), :mod:`.cli`.
"""

from ..address import bind_address, parse_hostport
from ..modbus import BITS_PER_CHAR, SILENT_CHARS, rtu_bus_time
from .cli import cli_main
from .contact import ContactFn, HeldSphere, contact_at_bytes, hand_model_fingertips, sphere_contact
from .device import Emulator
from .gripper import MODE_SCISSOR_BYTE, GripperModel
from .servers import RtuServer, TcpServer
from .service import EmulatorStats, FaultInjector, RegisterServer

__all__ = [
    "BITS_PER_CHAR", "MODE_SCISSOR_BYTE", "SILENT_CHARS", "ContactFn", "Emulator",
    "EmulatorStats", "FaultInjector", "GripperModel", "HeldSphere", "RegisterServer", "RtuServer",
    "TcpServer", "bind_address", "cli_main", "contact_at_bytes", "hand_model_fingertips",
    "parse_hostport", "rtu_bus_time", "sphere_contact",
]
