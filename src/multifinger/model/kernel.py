"""Straight-line arithmetic for forward kinematics and Jacobians: a tracer with constant folding.

A kinematic formula is written once over :class:`Sym` values.  Tracing it records one Python
statement per arithmetic operation, with every product by 0 or ±1 and every sum with 0
folded away (a palm-aligned finger's rotation is mostly zeros), and :meth:`Tape.compile`
turns the record into a function.  Compiled for floats (``math.cos``, ``x if c else y``) it
evaluates one configuration with no NumPy call; compiled for columns (``np.cos``,
``np.where``) it evaluates N configurations on (N,) arrays — the same operations in the
same order.  On floats, a temporary used once is written into the expression that uses it
(:func:`_inline_single_use`: fewer stores and loads, the same floats).

Folding is exact for finite inputs (x·0 = 0, x·1 = x, x + 0 = x, −(−x) = x), which the callers
check; (a + b) − a is taken as b, which differs from the float difference by at most one
rounding of a + b.
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from typing import Protocol

import numpy as np

_TEMP = re.compile(r"\bt\d+\b")


class Sym:
    """A traced value: a known constant ``c`` or the name of a recorded temporary."""

    __slots__ = ("c", "name", "tape")

    def __init__(self, tape: Tape, c: float | None, name: str | None):
        self.tape, self.c, self.name = tape, c, name

    @property
    def ref(self) -> str:
        """Source text of this value."""
        if self.c is not None:
            return repr(self.c) if self.c >= 0 else f"({self.c!r})"
        assert self.name is not None
        return self.name

    def _lift(self, other: Sym | float) -> Sym:
        return other if isinstance(other, Sym) else self.tape.const(other)

    def __add__(self, other: Sym | float) -> Sym:
        o = self._lift(other)
        if self.c is not None and o.c is not None:
            return self.tape.const(self.c + o.c)
        if self.c == 0.0:
            return o
        if o.c == 0.0:
            return self
        t = self.tape
        if o.name in t.negated:  # a + (−b) = a − b
            return self - t.negated[o.name]
        if self.name in t.negated:  # (−a) + b = b − a
            return o - t.negated[self.name]
        r = t.emit(f"{self.ref} + {o.ref}")
        t.sums[r.name] = (self, o)
        return r

    __radd__ = __add__

    def __sub__(self, other: Sym | float) -> Sym:
        o = self._lift(other)
        if self.c is not None and o.c is not None:
            return self.tape.const(self.c - o.c)
        if o.c == 0.0:
            return self
        if self.c == 0.0:
            return -o
        t = self.tape
        if self.name in t.sums:  # (a + b) − a = b, (a + b) − b = a: equal up to the
            a, b = t.sums[self.name]  # rounding of a + b, and the more accurate of the two
            if a is o or (a.name is not None and a.name == o.name):
                return b
            if b is o or (b.name is not None and b.name == o.name):
                return a
        if o.name in t.negated:  # a − (−b) = a + b
            return self + t.negated[o.name]
        return t.emit(f"{self.ref} - {o.ref}")

    def __rsub__(self, other: Sym | float) -> Sym:
        return self._lift(other) - self

    def __mul__(self, other: Sym | float) -> Sym:
        o = self._lift(other)
        if self.c is not None and o.c is not None:
            return self.tape.const(self.c * o.c)
        for a, b in ((self, o), (o, self)):
            if a.c == 0.0:
                return self.tape.const(0.0)
            if a.c == 1.0:
                return b
            if a.c == -1.0:
                return -b
        r = self.tape.emit(f"{self.ref} * {o.ref}")
        if o.c is not None:
            self.tape.scaled[r.name] = (self, o.c)
        elif self.c is not None:
            self.tape.scaled[r.name] = (o, self.c)
        return r

    __rmul__ = __mul__

    def __neg__(self) -> Sym:
        t = self.tape
        if self.c is not None:
            return t.const(-self.c)
        if self.name in t.negated:
            return t.negated[self.name]
        if self.name in t.scaled:  # −(x·k) = x·(−k)
            x, k = t.scaled[self.name]
            r = t.emit(f"{x.ref} * {t.const(-k).ref}")
            t.scaled[r.name] = (x, -k)
        else:
            r = t.emit(f"-{self.ref}")
        t.negated[r.name] = self
        return r


class Kernel(Protocol):
    """A compiled formula: called with its input sequences, returns its outputs."""

    source: str

    def __call__(self, *args: Sequence) -> tuple: ...


class Tape:
    """The record of a traced formula: inputs, one statement per operation, outputs."""

    def __init__(self) -> None:
        self.lines: list[tuple[str, str, str]] = []  # (target, scalar text, batch text)
        self._n = 0
        # algebra on recorded temporaries, for folding: r = a + b, r = −a, r = x·k
        self.sums: dict[str | None, tuple[Sym, Sym]] = {}
        self.negated: dict[str | None, Sym] = {}
        self.scaled: dict[str | None, tuple[Sym, float]] = {}

    def const(self, x: float) -> Sym:
        """A known constant."""
        return Sym(self, float(x), None)

    def emit(self, expr: str, batch: str | None = None) -> Sym:
        """Record ``expr`` as a new temporary (``batch``: its text on (N,) columns, if
        different)."""
        name = f"t{self._n}"
        self._n += 1
        self.lines.append((name, expr, expr if batch is None else batch))
        return Sym(self, None, name)

    def le(self, x: Sym, bound: Sym | float) -> Sym:
        """The condition x ≤ bound (a bool, or an (N,) bool column)."""
        return self.emit(f"{x.ref} <= {x._lift(bound).ref}")

    def minimum(self, a: Sym, b: Sym) -> Sym:
        """min(a, b) (np.minimum on columns)."""
        if a.c is not None and b.c is not None:
            return self.const(min(a.c, b.c))
        return self.emit(f"min({a.ref}, {b.ref})", f"minimum({a.ref}, {b.ref})")

    def both(self, a: Sym, b: Sym) -> Sym:
        """The condition a and b."""
        return self.emit(f"{a.ref} and {b.ref}", f"{a.ref} & {b.ref}")

    def select(self, cond: Sym, a: Sym | float, b: Sym | float) -> Sym:
        """``a`` where ``cond`` holds, else ``b`` (np.where on columns)."""
        a, b = cond._lift(a), cond._lift(b)
        if a.c is not None and a.c == b.c:
            return a
        return self.emit(f"({a.ref} if {cond.ref} else {b.ref})", f"where({cond.ref}, {a.ref}, {b.ref})")

    def read(self, arg: str, i: int) -> Sym:
        """Element ``i`` of the input sequence ``arg``."""
        return self.emit(f"{arg}[{i}]")

    def cos(self, x: Sym) -> Sym:
        """cos x (folded for a constant)."""
        return self.const(math.cos(x.c)) if x.c is not None else self.emit(f"cos({x.ref})")

    def sin(self, x: Sym) -> Sym:
        """sin x (folded for a constant)."""
        return self.const(math.sin(x.c)) if x.c is not None else self.emit(f"sin({x.ref})")

    def source(self, name: str, args: Sequence[str], outputs: Sequence[Sym],
               batch: bool = False) -> str:
        """Python source of the function ``name(*args)`` returning the outputs as a tuple
        (statements no output depends on are left out); ``batch``: the text for columns."""
        live = {o.name for o in outputs if o.name is not None}
        kept: list[tuple[str, str]] = []
        for target, scalar, vector in reversed(self.lines):
            if target in live:
                expr = vector if batch else scalar
                kept.append((target, expr))
                live.update(_TEMP.findall(expr))
        kept.reverse()
        if not batch:  # on floats, a temporary used once is written into its one use
            kept = _inline_single_use(kept, {o.name for o in outputs if o.name is not None})
        body = "\n".join(f"    {t} = {e}" for t, e in kept) or "    pass"
        out = ", ".join(o.ref for o in outputs)
        return f"def {name}({', '.join(args)}):\n{body}\n    return ({out}{',' if len(outputs) == 1 else ''})\n"

    def compile(self, name: str, args: Sequence[str], outputs: Sequence[Sym],
                batch: bool = False) -> Kernel:
        """The traced formula as a function on floats (math.cos/sin) or, with ``batch``, on
        (N,) columns (np.cos/sin/where)."""
        src = self.source(name, args, outputs, batch)
        env: dict = ({"cos": np.cos, "sin": np.sin, "where": np.where, "minimum": np.minimum} if batch
                     else {"cos": math.cos, "sin": math.sin})
        exec(compile(src, f"<multifinger kernel {name}>", "exec"), env)
        fn = env[name]
        fn.source = src  # the generated code, for inspection
        return fn


#: the deepest nesting of inlined temporaries in one expression (the parser's limit is 200)
_MAX_DEPTH = 40


def _inline_single_use(lines: list[tuple[str, str]], outputs: set[str]) -> list[tuple[str, str]]:
    """The statements with every temporary that is used exactly once (and is no output)
    substituted, parenthesised, into the statement that uses it: the same operations in the
    same order — so the same floats — with fewer names to store and load."""
    uses: dict[str, int] = {}
    for _, expr in lines:
        for name in _TEMP.findall(expr):
            uses[name] = uses.get(name, 0) + 1
    inlined: dict[str, tuple[str, int]] = {}  # name -> (parenthesised text, nesting depth)
    out = []
    for target, expr in lines:
        depth = 0

        def sub(m: re.Match[str]) -> str:
            nonlocal depth
            got = inlined.pop(m.group(0), None)
            if got is None:
                return m.group(0)
            depth = max(depth, got[1])
            return got[0]

        text = _TEMP.sub(sub, expr)
        if uses.get(target, 0) == 1 and target not in outputs and depth < _MAX_DEPTH:
            inlined[target] = (f"({text})", depth + 1)
        else:
            out.append((target, text))
    return out


def gather_columns(values: Sequence, n: int) -> np.ndarray:
    """A batched kernel's outputs — (n,) columns, or floats where an output is constant —
    as one (n, len(values)) array."""
    out = np.empty((n, len(values)))
    for i, v in enumerate(values):
        out[:, i] = v
    return out
