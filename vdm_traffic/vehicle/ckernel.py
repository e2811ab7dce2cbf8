"""The float kernel emitted as C from the same trace as the Python one, compiled into a CPython extension.

`codegen.trace` records the generic step on symbolic values; `codegen` emits it as Python,
this module as C with the same operations in the same order (`_C_TEMPLATES` mirrors
`codegen._TEMPLATES`: a < b ? a : b for minimum, libm for the math functions, which Python's
`math` calls too, an inline bisect_right for the table lookups), so with no contraction into
fused multiply-adds (`cbuild.FLAGS`) the results are bit-identical (tests/test_ckernel.py).
C types are inferred: the gear, bisect results and lookups in integer tables are `long`,
comparisons and & | `int`, the rest `double`. Python's errors are kept: a division by zero,
a math domain or range error, an index out of range set a flag, and the call raises the
exception Python would have raised (ZeroDivisionError, ValueError, OverflowError, IndexError).

The extension has one METH_FASTCALL function per form, `step(x, ..., mu, n, h)` (15 arguments)
and `step_packed(n, h, state, controls, road)`; both return (VehicleState, Forces) built
directly as instances of those classes (`_bind` passes them once at load).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Callable

from vdm_traffic.vehicle.cbuild import C_SHARED, NAME_MARK, BuildError, code_digest, load_extension, load_keyed, plain
from vdm_traffic.vehicle.codegen import (_TEMPLATES, INVARIANT_INPUTS, START_NAMES, STATE_NAMES, Sym, Trace, _Emitter,
                                        trace)
from vdm_traffic.vehicle.integrate import HOLD_TIME
from vdm_traffic.vehicle.state import Controls, Forces, ModelParams, Road, VehicleState

# codegen._TEMPLATES in C; k_* are the checked helpers of _RUNTIME, {n} a table's length
_C_TEMPLATES: dict[str, str] = {
    "add": "{0} + {1}", "sub": "{0} - {1}", "mul": "{0} * {1}", "div": "k_div({0}, {1})", "neg": "-{0}",
    "lt": "{0} < {1}", "gt": "{0} > {1}", "le": "{0} <= {1}", "ge": "{0} >= {1}", "and": "{0} & {1}",
    "or": "{0} | {1}", "minimum": "{0} < {1} ? {0} : {1}", "maximum": "{0} > {1} ? {0} : {1}",
    "where": "{0} ? {1} : {2}", "clip": "{0} < {1} ? {1} : {0} > {2} ? {2} : {0}",
    "abs": "fabs({0})", "sin": "k_m1(sin({0}), {0}, 0)", "cos": "k_m1(cos({0}), {0}, 0)",
    "tan": "k_m1(tan({0}), {0}, 0)", "tanh": "tanh({0})", "sqrt": "k_m1(sqrt({0}), {0}, 0)",
    "take": "k_take_{t}({0}, {n}, {1})", "bisect": "k_bisect({0}, {n}, {1}) - 1", "atan": "atan({0})",
    "atan2": "atan2({0}, {1})", "asin": "k_m1(asin({0}), {0}, 0)", "exp": "k_m1(exp({0}), {0}, 1)",
}
assert _C_TEMPLATES.keys() == _TEMPLATES.keys()
_NUMERIC = {"add", "sub", "mul", "neg", "abs", "minimum", "maximum", "where", "clip"}
_MATH = {"div", "sin", "cos", "tan", "tanh", "sqrt", "atan", "atan2", "asin", "exp"}
_ERRORS = ("ZeroDivisionError, \"float division by zero\"", "ValueError, \"math domain error\"",
           "OverflowError, \"math range error\"", "IndexError, \"tuple index out of range\"",
           "OverflowError, \"cannot convert float infinity to integer\"",
           "ValueError, \"cannot convert float NaN to integer\"")


class Unsupported(BuildError):
    """The trace has something the C emitter does not handle (the Python kernel runs instead)."""


def _kind(value: Any) -> str:
    if isinstance(value, bool):
        return "int"
    if isinstance(value, int):
        return "long"
    if isinstance(value, float):
        return "double"
    raise Unsupported(f"a constant of type {type(value).__name__} in the trace")


class _CEmitter(_Emitter):
    """`codegen._Emitter` writing C: the same named temporaries and inlining, C types inferred."""

    def __init__(self, tr: Trace):
        super().__init__(tr.new_state, tr.forces)
        self.types: dict[Sym, str] = {}
        for s in self.nodes:
            self.types[s] = self._infer(s)

    def kind(self, value: Any) -> str:
        return self.types[value] if isinstance(value, Sym) else _kind(value)

    def _infer(self, s: Sym) -> str:
        if s.op == "input":
            return "long" if s.name in ("gear", "gear_0") else "double"
        if s.op in ("lt", "gt", "le", "ge"):
            return "int"
        if s.op in _MATH:
            return "double"
        if s.op == "bisect":
            if self._table_kind(s.args[0]) != "double":
                raise Unsupported("a bisect on a table that is not all floats")
            return "long"
        if s.op == "take":
            if self.kind(s.args[1]) == "double":
                raise Unsupported("a table index that is a float")
            return self._table_kind(s.args[0])
        values = [self.kind(a) for a in (s.args[1:] if s.op == "where" else s.args)]
        if s.op in ("and", "or"):
            if "double" in values:
                raise Unsupported(f"{s.op} on a float")
            return "int" if values == ["int", "int"] else "long"
        if s.op in ("where", "minimum", "maximum", "clip") and len(set(values)) > 1 and "double" in values:
            raise Unsupported(f"{s.op} choosing between an int and a float (Python's result type varies)")
        if s.op not in _NUMERIC:
            raise Unsupported(f"no C form of {s.op!r}")
        return "double" if "double" in values else "long"

    @staticmethod
    def _table_kind(table: Any) -> str:
        if not isinstance(table, tuple) or not table:
            raise Unsupported("a lookup in something other than a tuple")
        kinds = {_kind(v) for v in table}
        if kinds <= {"int", "long"}:
            return "long"
        if kinds == {"double"}:
            return "double"
        raise Unsupported("a table mixing ints and floats")

    def const(self, value: Any) -> str:
        if isinstance(value, tuple):
            name, _ = self.constants.setdefault(id(value), (f"_k{len(self.constants)}", value))
            return name
        kind = _kind(value)
        if kind != "double":
            text = str(int(value)) + ("L" if kind == "long" else "")
        elif math.isnan(value):
            text = "NAN"
        elif math.isinf(value):
            text = "INFINITY" if value > 0 else "-INFINITY"
        else:
            text = float.__repr__(value)
        return f"({text})" if text.startswith("-") else text

    def expr(self, s: Sym, names: dict[Sym, str]) -> str:
        args = [self.ref(a, names) for a in s.args]
        if s.op == "abs" and self.kind(s.args[0]) != "double":
            return f"(labs({args[0]}))"
        table = s.args[0] if s.op in ("take", "bisect") else None
        extra = {"t": self._table_kind(table)[0], "n": len(table)} if table is not None else {}
        return "(" + _C_TEMPLATES[s.op].format(*args, **extra) + ")"

    def lines(self, section: str, names: dict[Sym, str] | None = None) -> list[str]:
        names = names or self.names
        return [f"{names[s]} = {self.expr(s, names)[1:-1]};" for s in self.statements(section)]

    def carry(self, pending: list[tuple[Sym, Any]], names: dict[Sym, str]) -> list[str]:
        """The state carried into the next substep all at once, through temporaries (Python's tuple assignment)."""
        temps = [f"{self.types[old]} _n{i} = {self.ref(new, names)};" for i, (old, new) in enumerate(pending)]
        return ["{ " + " ".join(temps) + " " + " ".join(f"{old.name} = _n{i};" for i, (old, _) in
                                                        enumerate(pending)) + " }"]

    def declarations(self, start: list[Sym]) -> list[str]:
        by_type: dict[str, list[str]] = {}
        held_inputs = set(start)
        for s in [*start, *self.nodes]:
            if s in self.section and (s.op != "input" or s in held_inputs) and s in self.named:
                by_type.setdefault(self.types[s], []).append(self.names[s])
        return [f"{t} {', '.join(dict.fromkeys(v))};" for t, v in sorted(by_type.items())]

    def tables(self) -> list[str]:
        out = []
        for name, table in self.constants.values():
            kind = self._table_kind(table)
            out.append(f"static const {kind} {name}[{len(table)}] = {{{', '.join(self.const(v) for v in table)}}};")
        return out


def c_source(params: ModelParams, kinematic: bool = False) -> str:
    """The C extension's source for this vehicle (its module name is cbuild.NAME_MARK)."""
    tr = trace(params, kinematic)
    em = _CEmitter(tr)
    state, start, new_state, forces = tr.state, tr.start, tr.new_state, tr.forces
    for old, new in zip(state, new_state):
        if em.kind(new) != em.types[old]:
            raise Unsupported(f"the new {old.name} is {em.kind(new)}, not {em.types[old]}")
    ind = "    "
    body = [ind + line for line in em.lines("pre")]
    loop = em.loop_lines(state, new_state)
    held = [f"{s.name} = {n};" for s, n in zip(start, START_NAMES) if s in em.section]
    held += em.lines("held")
    if tr.hold_blocks():  # `hold_substeps(h)` = int(HOLD_TIME / h + 1e-9), at least 1
        body.append(ind + f"long done = 0, block, hold = k_hold(k_div({float.__repr__(HOLD_TIME)}, h) + 1e-09);")
        body.append(ind + "for (;;) {")
        body += [2 * ind + line for line in held]
        body.append(2 * ind + "block = n - done < hold ? n - done : hold;")
        body.append(2 * ind + "done += block;")
        body.append(2 * ind + "if (done >= n) break;")
        body.append(2 * ind + "for (long i = 0; i < block; i++) {")
        body += [3 * ind + line for line in loop]
        body += [2 * ind + "}", ind + "}", ind + "for (long i = 0; i < block - 1; i++) {"]
    else:
        body += [ind + line for line in held]
        body.append(ind + "for (long i = 0; i < n - 1; i++) {")
    body += [2 * ind + line for line in loop] + [ind + "}"]
    # the last substep, peeled: the force breakdown reads its inputs and intermediate values
    body += [ind + line for line in em.lines("body") + em.lines("post")]
    body.append(ind + "if (kerr) return k_raise();")
    body.append(ind + "PyObject *sv[] = {" + ", ".join(_box(em, v) for v in new_state) + "};")
    body.append(ind + "PyObject *fv[] = {" + ", ".join(_box(em, v) for v in forces) + "};")
    body.append(ind + "return k_result(sv, fv);")
    decl = [ind + line for line in em.declarations(start)]
    params_c = ", ".join(f"{'long' if n == 'gear' else 'double'} {n}" for n in STATE_NAMES) + ", " + \
        ", ".join(f"double {n}" for n in INVARIANT_INPUTS[:-1]) + ", long n, double h"
    core = [f"static PyObject *kcore({params_c}) {{", ind + "kerr = 0;", *decl, *body, "}"]
    return "\n".join([_RUNTIME, *em.tables(), "", *core, _wrappers()]) + "\n"


def kernel_key(params: ModelParams, kinematic: bool) -> str | None:
    """What `c_source(params, kinematic)` depends on, as one string for `cbuild.load_keyed`: the parameters'
    repr (exact for floats) and the code of this package, whose functions the trace runs; None when a
    parameter is not a plain number, string or tuple of them (a repr that may round)."""
    digest = code_digest(Path(__file__).parent)
    return f"{digest}\0{kinematic}\0{params!r}" if digest is not None and plain(params) else None


def _box(em: _CEmitter, value: Any) -> str:
    kind = em.kind(value)
    ref = em.ref(value, em.names)
    return {"double": "PyFloat_FromDouble", "long": "PyLong_FromLong", "int": "PyBool_FromLong"}[kind] + f"({ref})"


def c_kernel(params: ModelParams, kinematic: bool = False, packed: bool = False
             ) -> Callable[..., tuple[VehicleState, Forces]]:
    """The C kernel of one vehicle (compiled on first use, then loaded from the disk cache, `cbuild`);
    the same calling convention as `codegen.compile_kernel`. Raises BuildError when it cannot be built."""
    key = kernel_key(params, kinematic)
    module = (load_extension(c_source(params, kinematic)) if key is None
              else load_keyed(key, lambda: c_source(params, kinematic)))
    module._bind(VehicleState, Forces)
    return module.step_packed if packed else module.step


def _wrappers() -> str:
    n_state, n_controls, n_road = len(STATE_NAMES), len(Controls._fields), len(Road._fields)
    def parse(src: str) -> str:
        return " ".join(f"K_{'L' if n == 'gear' else 'D'}({n}, {src}[{i}])" for i, n in enumerate(STATE_NAMES))
    parse_inv = " ".join(f"K_D({n}, a[{n_state + i}])" for i, n in enumerate(INVARIANT_INPUTS[:-1]))
    packed_inv = " ".join(f"K_D({n}, c[{i}])" for i, n in enumerate(Controls._fields)) + " " + \
        " ".join(f"K_D({n}, r[{i}])" for i, n in enumerate(Road._fields))
    call = ", ".join((*STATE_NAMES, *INVARIANT_INPUTS[:-1], "n", "h"))
    n_args = n_state + len(INVARIANT_INPUTS) + 1
    return _WRAPPERS.format(n_args=n_args, parse_state=parse("a"), parse_inv=parse_inv,
                            call=call, n_state=n_state, n_controls=n_controls, n_road=n_road,
                            parse_packed=parse("s") + " " + packed_inv, n_forces=len(Forces._fields),
                            module=NAME_MARK)


_RUNTIME = r"""#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
""" + C_SHARED + r"""
static PyTypeObject *State_T, *Forces_T;
static int kerr;  /* the first Python error of this call, 1-based into k_raise's list; 0: none */
static inline void k_fail(int code) { if (!kerr) kerr = code; }
static inline double k_div(double a, double b) { if (b == 0.0) k_fail(1); return a / b; }
/* Python's math_1: NaN from a number is a domain error, inf from a finite number a range (exp) or domain error */
static inline double k_m1(double r, double x, int can_overflow) {
    if (isnan(r) && !isnan(x)) k_fail(2);
    else if (isinf(r) && isfinite(x)) k_fail(can_overflow ? 3 : 2);
    return r;
}
static inline long k_index(long len, long i) {
    if (i < 0) i += len;  /* Python's negative indices */
    if (i < 0 || i >= len) { k_fail(4); return 0; }
    return i;
}
static inline double k_take_d(const double *t, long len, long i) { return t[k_index(len, i)]; }
static inline long k_take_l(const long *t, long len, long i) { return t[k_index(len, i)]; }
/* integrate.hold_substeps: int(q), at least 1 (beyond 9e18 substeps more than any n: the same blocks) */
static inline long k_hold(double q) {
    if (isinf(q)) { k_fail(5); return 1; }
    if (isnan(q)) { k_fail(6); return 1; }
    return q < 2.0 ? 1 : q >= 9.0e18 ? 9000000000000000000L : (long)q;
}
static PyObject *k_raise(void) {
    switch (kerr) {
""" + "".join(f"    case {i + 1}: PyErr_SetString(PyExc_{e}); break;\n" for i, e in enumerate(_ERRORS)) + r"""    }
    return NULL;
}
/* (State(*sv), Forces(*fv)), owning the items */
static PyObject *k_result(PyObject **sv, PyObject **fv) {
    if (!State_T || !Forces_T) {
        PyErr_SetString(PyExc_RuntimeError, "the kernel's result types are not bound (_bind)");
        for (int i = 0; i < @NS@; i++) Py_XDECREF(sv[i]);
        for (int i = 0; i < @NF@; i++) Py_XDECREF(fv[i]);
        return NULL;
    }
    PyObject *s = k_new(State_T, sv, @NS@), *f = k_new(Forces_T, fv, @NF@), *res = NULL;
    if (s && f && (res = PyTuple_New(2))) {
        PyTuple_SET_ITEM(res, 0, s);
        PyTuple_SET_ITEM(res, 1, f);
        return res;
    }
    Py_XDECREF(s); Py_XDECREF(f);
    return NULL;
}
""".replace("@NS@", str(len(STATE_NAMES))).replace("@NF@", str(len(Forces._fields)))

_WRAPPERS = r"""
#define K_D(v, o) double v = PyFloat_AsDouble(o); if (v == -1.0 && PyErr_Occurred()) goto fail;
#define K_L(v, o) long v = PyLong_AsLong(o); if (v == -1 && PyErr_Occurred()) goto fail;

static PyObject *k_items(PyObject *o, Py_ssize_t n) {{
    PyObject *t = PyTuple_Check(o) ? (Py_INCREF(o), o) : PySequence_Tuple(o);
    if (t && PyTuple_GET_SIZE(t) != n) {{
        if (PyTuple_GET_SIZE(t) > n)
            PyErr_Format(PyExc_ValueError, "too many values to unpack (expected %zd)", n);
        else
            PyErr_Format(PyExc_ValueError, "not enough values to unpack (expected %zd, got %zd)", n,
                         PyTuple_GET_SIZE(t));
        Py_DECREF(t);
        return NULL;
    }}
    return t;
}}

static PyObject *step(PyObject *self, PyObject *const *a, Py_ssize_t nargs) {{
    if (nargs != {n_args}) {{
        PyErr_Format(PyExc_TypeError, "kernel() takes {n_args} positional arguments but %zd were given", nargs);
        return NULL;
    }}
    {parse_state}
    {parse_inv}
    K_L(n, a[{n_args} - 2]) K_D(h, a[{n_args} - 1])
    return kcore({call});
fail:
    return NULL;
}}

static PyObject *step_packed(PyObject *self, PyObject *const *a, Py_ssize_t nargs) {{
    PyObject *st = NULL, *ct = NULL, *rt = NULL, *res = NULL;
    if (nargs != 5) {{
        PyErr_Format(PyExc_TypeError, "kernel() takes 5 positional arguments but %zd were given", nargs);
        return NULL;
    }}
    K_L(n, a[0]) K_D(h, a[1])
    if (!(st = k_items(a[2], {n_state})) || !(ct = k_items(a[3], {n_controls})) || !(rt = k_items(a[4], {n_road})))
        goto fail;
    PyObject **s = ((PyTupleObject *)st)->ob_item, **c = ((PyTupleObject *)ct)->ob_item,
        **r = ((PyTupleObject *)rt)->ob_item;
    {parse_packed}
    res = kcore({call});
fail:
    Py_XDECREF(st); Py_XDECREF(ct); Py_XDECREF(rt);
    return res;
}}

static PyObject *bind(PyObject *self, PyObject *const *a, Py_ssize_t nargs) {{
    if (nargs != 2 || !PyType_Check(a[0]) || !PyType_Check(a[1])
            || !PyType_IsSubtype((PyTypeObject *)a[0], &PyTuple_Type)
            || !PyType_IsSubtype((PyTypeObject *)a[1], &PyTuple_Type)) {{
        PyErr_SetString(PyExc_TypeError, "_bind(State, Forces): two tuple subclasses");
        return NULL;
    }}
    Py_INCREF(a[0]); Py_INCREF(a[1]);
    Py_XDECREF(State_T); Py_XDECREF(Forces_T);
    State_T = (PyTypeObject *)a[0]; Forces_T = (PyTypeObject *)a[1];
    Py_RETURN_NONE;
}}

static PyMethodDef k_methods[] = {{
    {{"step", (PyCFunction)(void (*)(void))step, METH_FASTCALL, "step(x, ..., mu, n, h) -> (VehicleState, Forces)"}},
    {{"step_packed", (PyCFunction)(void (*)(void))step_packed, METH_FASTCALL,
     "step_packed(n, h, state, controls, road) -> (VehicleState, Forces)"}},
    {{"_bind", (PyCFunction)(void (*)(void))bind, METH_FASTCALL, "_bind(VehicleState, Forces)"}},
    {{NULL, NULL, 0, NULL}}
}};
static struct PyModuleDef k_module = {{PyModuleDef_HEAD_INIT, "{module}", NULL, -1, k_methods}};
PyMODINIT_FUNC PyInit_{module}(void) {{ return PyModule_Create(&k_module); }}
"""
