"""Shared test oracles written from first principles (never through the package):
elementary rotations and central finite differences."""

import numpy as np


def Rx(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def Ry(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def fd(f, x, eps=1e-6):
    """Central finite-difference Jacobian of a vector function."""
    x = np.asarray(x, float)
    cols = []
    for i in range(len(x)):
        d = np.zeros_like(x)
        d[i] = eps
        cols.append((np.asarray(f(x + d)) - np.asarray(f(x - d))) / (2 * eps))
    return np.column_stack(cols)


def vee_fd(Rp, Rm, R, eps):
    """ω from (R(x+ε) − R(x−ε)) / 2ε · Rᵀ, the skew part (spatial angular velocity)."""
    W = (Rp - Rm) / (2 * eps) @ R.T
    return 0.5 * np.array([W[2, 1] - W[1, 2], W[0, 2] - W[2, 0], W[1, 0] - W[0, 1]])


def twist_fd(f, x, eps=1e-6):
    """Columns [ṗ; ω] of the central finite difference of x ↦ (p, R)."""
    x = np.asarray(x, float)
    _, R0 = f(x)
    cols = []
    for i in range(len(x)):
        d = np.zeros_like(x)
        d[i] = eps
        pp, Rp = f(x + d)
        pm, Rm = f(x - d)
        cols.append(np.concatenate([(pp - pm) / (2 * eps), vee_fd(Rp, Rm, R0, eps)]))
    return np.column_stack(cols)


def hx(s: str) -> bytes:
    """Bytes from a hex string with spaces ("09 10 03 E8")."""
    return bytes.fromhex(s)


def modbus_crc(data: bytes) -> bytes:
    """CRC-16/MODBUS computed bitwise as the Modbus serial-line spec gives it
    (polynomial 0xA001 reflected, init 0xFFFF), low byte first."""
    c = 0xFFFF
    for b in data:
        c ^= b
        for _ in range(8):
            c = (c >> 1) ^ 0xA001 if c & 1 else c >> 1
    return bytes((c & 0xFF, c >> 8))


def rtu(s: "str | bytes") -> bytes:
    """An RTU frame: the body (hex string or bytes) followed by its CRC."""
    body = hx(s) if isinstance(s, str) else s
    return body + modbus_crc(body)
