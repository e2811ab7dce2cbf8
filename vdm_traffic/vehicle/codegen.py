"""Float kernels generated from the one physics source by tracing.

A single vehicle on plain floats spends most of its time on Python overhead, not on
arithmetic: calls through the backend, the rates closure, tuple packing. `trace` runs the
generic code (`dynamics.step_constants`, `dynamics.make_rates`, `integrate.advance`,
`dynamics.forces_of`) once on symbolic values (`TraceOps`), with the vehicle's parameters as
plain numbers; `compile_kernel` emits the graph as one straight-line Python function (and
`ckernel` the same graph as C; `kernels.float_kernel` picks one):

    def kernel(x, y, yaw, vx, vy, r, gear, throttle, brake, steer, grade, bank, mu, n, h):
        <what depends only on parameters, controls, road and h>  (hoisted out of the loop)
        [pacejka: per hold block of <= integrate.HOLD_TIME: <what depends on the block's start state>]
        for _ in range(n):
            <one substep>
        <force breakdown of the last substep>
        return VehicleState(...), Forces(...)

Arithmetic on two parameters folds to a constant during the trace; every other operation is
emitted exactly as `FloatOps` performs it, in the same order, so the kernel's results are
bit-identical to the generic float path (tested). Physics is still written once. The math
functions, tables and constructors the kernel calls are default arguments (locals, not global
look-ups in the substep loop).
"""

from __future__ import annotations

from bisect import bisect_right
import itertools
import math
import re
from typing import Any, Callable, NamedTuple

from vdm_traffic.vehicle.backend import FloatOps
from vdm_traffic.vehicle.dynamics import forces_of, make_rates, step_constants
from vdm_traffic.vehicle.integrate import advance, hold_substeps
from vdm_traffic.vehicle.state import Controls, Forces, ModelParams, Road, VehicleState

STATE_NAMES = VehicleState._fields
INVARIANT_INPUTS = (*Controls._fields, *Road._fields, "h")
START_NAMES = ("vx", "vy", "yaw_rate", "gear")  # the state arguments `make_rates` takes its `start` from
# how FloatOps computes each operation; an operand appearing twice in its template is bound to a name
_TEMPLATES: dict[str, str] = {
    "add": "{0} + {1}", "sub": "{0} - {1}", "mul": "{0} * {1}", "div": "{0} / {1}", "neg": "-{0}",
    "lt": "{0} < {1}", "gt": "{0} > {1}", "le": "{0} <= {1}", "ge": "{0} >= {1}", "and": "{0} & {1}",
    "or": "{0} | {1}", "minimum": "{0} if {0} < {1} else {1}", "maximum": "{0} if {0} > {1} else {1}",
    "where": "{1} if {0} else {2}", "clip": "{1} if {0} < {1} else {2} if {0} > {2} else {0}",
    "abs": "abs({0})", "sin": "_sin({0})", "cos": "_cos({0})", "tan": "_tan({0})", "tanh": "_tanh({0})",
    "sqrt": "_sqrt({0})", "take": "{0}[{1}]", "bisect": "_bisect({0}, {1}) - 1", "atan": "_atan({0})",
    "atan2": "_atan2({0}, {1})", "asin": "_asin({0})", "exp": "_exp({0})",
}
_GLOBALS = {"_sin": math.sin, "_cos": math.cos, "_tan": math.tan, "_tanh": math.tanh, "_sqrt": math.sqrt,
            "_atan": math.atan, "_atan2": math.atan2, "_asin": math.asin, "_exp": math.exp,
            "_bisect": bisect_right, "_hold_substeps": hold_substeps, "_State": VehicleState, "_Forces": Forces,
            "_tuple_new": tuple.__new__}  # what a NamedTuple's own __new__ calls, without its Python frame


def _binary(op: str, reflected: bool = False) -> Callable[[Any, Any], Any]:
    """The operator method recording `op` (reflected: Python called b.__rop__(a) for a op b)."""
    return (lambda a, b: _op(op, b, a)) if reflected else (lambda a, b: _op(op, a, b))


class Sym:
    """A traced value: an input, or an operation on traced values and constants."""

    __slots__ = ("op", "args", "name", "varying", "held", "order")
    _counter = itertools.count()

    def __init__(self, op: str, args: tuple = (), name: str | None = None, varying: bool = False,
                 held: bool = False):
        self.op, self.args, self.name = op, args, name
        self.varying = varying or any(isinstance(a, Sym) and a.varying for a in args)
        # depends on the state at a hold block's start (computed once per block, `integrate.HOLD_TIME`)
        self.held = held or any(isinstance(a, Sym) and a.held for a in args)
        self.order = next(Sym._counter)  # creation order is a topological order

    def __bool__(self) -> bool:
        raise TypeError("the physics branches on a traced value: use xp.where / xp.minimum instead of `if`")

    def __eq__(self, other: object) -> bool:
        raise TypeError("== on a traced value")

    def __neg__(self) -> Sym:
        return _op("neg", self)

    __hash__ = object.__hash__
    __add__, __radd__ = _binary("add"), _binary("add", reflected=True)
    __sub__, __rsub__ = _binary("sub"), _binary("sub", reflected=True)
    __mul__, __rmul__ = _binary("mul"), _binary("mul", reflected=True)
    __truediv__, __rtruediv__ = _binary("div"), _binary("div", reflected=True)
    __and__, __rand__ = _binary("and"), _binary("and", reflected=True)
    __or__, __ror__ = _binary("or"), _binary("or", reflected=True)
    # comparisons have no reflected form: Python calls b > a for a < b
    __lt__, __gt__, __le__, __ge__ = _binary("lt"), _binary("gt"), _binary("le"), _binary("ge")


def _op(op: str, *args: Any) -> Sym:
    a, b = (*args, None)[:2]
    if op == "mul" and isinstance(a, Sym) and a.op == "neg" and isinstance(b, float):
        return Sym("mul", (a.args[0], -b))  # (-a) c == a (-c) exactly: one operation fewer
    return Sym(op, args)


def _traced(op: str, numeric: Callable) -> Callable:
    """A backend function: numeric on constants (folding), a traced node otherwise."""
    def fn(*args: Any) -> Any:
        return Sym(op, args) if any(isinstance(a, Sym) for a in args) else numeric(*args)
    return staticmethod(fn)


class TraceOps:
    """The backend interface of `FloatOps`, recording operations on `Sym` values."""

    sin, cos, tan = _traced("sin", math.sin), _traced("cos", math.cos), _traced("tan", math.tan)
    tanh, sqrt, abs = _traced("tanh", math.tanh), _traced("sqrt", math.sqrt), _traced("abs", abs)
    atan, atan2, asin, exp = _traced("atan", math.atan), _traced("atan2", math.atan2), _traced("asin", math.asin), \
        _traced("exp", math.exp)
    minimum, maximum = _traced("minimum", FloatOps.minimum), _traced("maximum", FloatOps.maximum)
    where, clip, take = _traced("where", FloatOps.where), _traced("clip", FloatOps.clip), _traced("take", FloatOps.take)

    @staticmethod
    def interp(x: Any, xs: tuple, ys: tuple, slopes: tuple) -> Any:
        """`FloatOps.interp`, the same operations: ys[i] + slopes[i] (x - xs[i]), i = bisect - 1."""
        if not isinstance(x, Sym):
            return FloatOps.interp(x, xs, ys, slopes)
        i = Sym("bisect", (xs, x))
        return TraceOps.take(ys, i) + TraceOps.take(slopes, i) * (x - TraceOps.take(xs, i))


class _Emitter:
    """Turns the traced graph into source: named temporaries for shared values, the rest inlined."""

    def __init__(self, loop_out: tuple, post_out: tuple):
        self.constants: dict[int, tuple[str, Any]] = {}
        loop_nodes = self._reachable(loop_out)
        nodes = sorted(loop_nodes | self._reachable(post_out), key=lambda s: s.order)
        # "pre": fixed over the outer step (hoisted); "held": once per hold block; "body": one substep;
        # "post": force breakdown
        self.section = {s: ("held" if s.held else "pre") if not s.varying else "body" if s in loop_nodes else "post"
                        for s in nodes}
        uses: dict[Sym, int] = {}
        self.named: set[Sym] = {s for s in nodes if s.op == "input"}
        for s in nodes:
            template = _TEMPLATES.get(s.op, "")
            for i, a in enumerate(s.args):
                if isinstance(a, Sym):
                    uses[a] = uses.get(a, 0) + 1
                    if template.count("{%d}" % i) > 1 or self.section[a] != self.section[s]:
                        self.named.add(a)
        self.named |= {s for s, n in uses.items() if n > 1}
        self.named |= {s for s in (*loop_out, *post_out) if isinstance(s, Sym)}
        self.nodes = nodes
        self.names = {s: s.name or f"t{i}" for i, s in enumerate(nodes)}

    @staticmethod
    def _reachable(outputs: tuple) -> set[Sym]:
        seen: set[Sym] = set()
        stack = [s for s in outputs if isinstance(s, Sym)]
        while stack:
            s = stack.pop()
            if s not in seen:
                seen.add(s)
                stack.extend(a for a in s.args if isinstance(a, Sym))
        return seen

    def const(self, value: Any) -> str:
        if isinstance(value, (bool, int, float)) and math.isfinite(value):
            return repr(value) if value > 0 or (value == 0 and math.copysign(1.0, value) > 0) else f"({value!r})"
        name, _ = self.constants.setdefault(id(value), (f"_k{len(self.constants)}", value))
        return name  # tables and non-finite numbers: module constants

    def ref(self, value: Any, names: dict[Sym, str]) -> str:
        if not isinstance(value, Sym):
            return self.const(value)
        return names[value] if value in self.named else self.expr(value, names)

    def expr(self, s: Sym, names: dict[Sym, str]) -> str:
        return "(" + _TEMPLATES[s.op].format(*(self.ref(a, names) for a in s.args)) + ")"

    def inputs_read(self, s: Sym) -> set[Sym]:
        """The inputs the statement computing s reads (through its inlined subexpressions)."""
        found: set[Sym] = set()
        for a in s.args:
            if isinstance(a, Sym):
                found |= {a} if a.op == "input" else set() if a in self.named else self.inputs_read(a)
        return found

    def statements(self, section: str) -> list[Sym]:
        return [s for s in self.nodes if self.section[s] == section and s in self.named and s.op != "input"]

    def lines(self, section: str, names: dict[Sym, str] | None = None) -> list[str]:
        names = names or self.names
        return [f"{names[s]} = {self.expr(s, names)[1:-1]}" for s in self.statements(section)]

    def loop_lines(self, state: list[Sym], new_state: tuple) -> list[str]:
        """One substep inside the loop, carrying the new state into the state names.

        A new value is written straight into its state variable when no later statement reads
        the old one (saves a temporary and the tuple assignment); the others are assigned at the end.
        """
        body = self.statements("body")
        position = {s: i for i, s in enumerate(body)}
        last_read: dict[Sym, int] = {}
        for i, s in enumerate(body):
            for inp in self.inputs_read(s):
                last_read[inp] = i
        names = dict(self.names)
        direct = {}
        for old, new in zip(state, new_state):
            if new is not old and isinstance(new, Sym) and new in position and names[new] == self.names[new] \
                    and last_read.get(old, -1) <= position[new]:
                names[new] = old.name
                direct[old] = new
        pending = [(old, new) for old, new in zip(state, new_state) if new is not old and old not in direct]
        assert not any(new in direct for _, new in pending), "a new state value is an overwritten old one"
        lines = self.lines("body", names)
        return lines + self.carry(pending, names) if pending else lines

    def carry(self, pending: list[tuple[Sym, Any]], names: dict[Sym, str]) -> list[str]:
        """The state values not written directly, carried into the state names at once (a tuple assignment)."""
        return [", ".join(o.name for o, _ in pending) + " = " + ", ".join(self.ref(n, names) for _, n in pending)]


class Trace(NamedTuple):
    """The traced step of one vehicle, ready for an emitter (Python here, C in `ckernel`)."""

    state: list  # the state inputs (Sym), in VehicleState's order
    start: list  # the hold block's start copies (Sym) of START_NAMES
    new_state: tuple  # the state after one substep (Sym or constants)
    forces: tuple  # the force breakdown of that substep
    emitter: "_Emitter"

    def hold_blocks(self) -> bool:
        """pacejka: the substeps run in hold blocks, the held part computed at each block's start."""
        return bool(self.emitter.statements("held"))


def trace(params: ModelParams, kinematic: bool) -> Trace:
    """Run the generic step (`advance` on `make_rates`, then `forces_of`) once on symbolic values."""
    state = [Sym("input", name=n, varying=True) for n in STATE_NAMES]
    inv = {n: Sym("input", name=n) for n in INVARIANT_INPUTS}
    controls = Controls(*(inv[n] for n in Controls._fields))
    road = Road(*(inv[n] for n in Road._fields))
    k = step_constants(controls, params, road, TraceOps, kinematic)
    # the state at the start of a hold block (what pacejka holds over it): copies taken before its substeps
    start = [Sym("input", name=f"{n}_0", held=True) for n in START_NAMES]
    new_state, out = advance(make_rates(params, k, TraceOps, tuple(start)), TraceOps, inv["h"], *state)
    _, _, _, vx, vy, r, _ = state
    forces = forces_of(out, k, params, r, vx, vy, TraceOps)
    return Trace(state, start, tuple(new_state), tuple(forces), _Emitter(tuple(new_state), tuple(forces)))


def _source(params: ModelParams, kinematic: bool, packed: bool = False) -> tuple[str, dict[str, Any]]:
    tr = trace(params, kinematic)
    state, start, new_state, forces, em = tr
    ind = "    "
    if packed:  # the state, controls and road as the tuples they are, n and h first (bound by `model.stepper`)
        src = ["def kernel(n, h, state, controls, road):"]
        src += [ind + f"{', '.join(fields)} = {name}"
                for fields, name in ((STATE_NAMES, "state"), (Controls._fields, "controls"), (Road._fields, "road"))]
    else:
        src = [f"def kernel({', '.join((*STATE_NAMES, *INVARIANT_INPUTS[:-1], 'n', 'h'))}):"]
    src += [ind + line for line in em.lines("pre")]
    loop = em.loop_lines(state, new_state)
    held = [f"{s.name} = {n}" for s, n in zip(start, START_NAMES) if s in em.section] + em.lines("held")
    if tr.hold_blocks():
        src.append(ind + "done, hold = 0, _hold_substeps(h)")
        src.append(ind + "while True:")
        src += [2 * ind + line for line in held]
        src.append(2 * ind + "block = n - done if n - done < hold else hold")
        src.append(2 * ind + "done += block")
        src.append(2 * ind + "if done >= n:")
        src.append(3 * ind + "break")
        src.append(2 * ind + "for _ in range(block):")
        src += [3 * ind + line for line in loop]
        src.append(ind + "for _ in range(block - 1):")
    else:
        src += [ind + line for line in held]
        src.append(ind + "for _ in range(n - 1):")
    src += [2 * ind + line for line in loop]
    # the last substep, peeled: the force breakdown reads its inputs and intermediate values
    src += [ind + line for line in em.lines("body") + em.lines("post")]
    src.append(ind + "return _tuple_new(_State, (" + ", ".join(em.ref(v, em.names) for v in new_state) + ")), "
               "_tuple_new(_Forces, (" + ", ".join(em.ref(f, em.names) for f in forces) + "))")
    namespace = dict(_GLOBALS)
    namespace.update({name: value for name, value in em.constants.values()})
    # the functions, tables and constructors it reads as defaults: locals (LOAD_FAST), not global look-ups
    words = set(re.findall(r"\w+", "\n".join(src[1:])))
    used = [name for name in namespace if name in words]
    src[0] = src[0][:-2] + "".join(f", {name}={name}" for name in used) + "):"
    return "\n".join(src) + "\n", namespace


def compile_kernel(params: ModelParams, kinematic: bool = False, packed: bool = False
                   ) -> Callable[..., tuple[VehicleState, Forces]]:
    """Generate and compile the float step kernel of one vehicle (~4 ms). packed: it takes
    (n, h, state, controls, road) instead of the 15 components (for `model.stepper`)."""
    source, namespace = _source(params, kinematic, packed)
    exec(compile(source, f"<vdm_traffic kernel {params.mass:g} kg{' kinematic' if kinematic else ''}>", "exec"),
         namespace)
    kernel = namespace["kernel"]
    kernel.source = source  # for inspection: print(compile_kernel(mp).source)
    return kernel
