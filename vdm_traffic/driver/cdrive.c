/* driver.drive in C (see cdrive.py): the common case, operation for operation as the Python; any other
 * case, and any input on which the Python raises, is handed to the Python drive() with the same arguments.
 * Each function names the Python it mirrors; expressions keep Python's left-to-right order. */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <float.h>
#include <math.h>
@SHARED@  /* cbuild.C_SHARED: k_bisect, k_new */

#define COAST_MIN_SPEED @COAST_MIN_SPEED@
#define LOW_SPEED_PEDAL_BAND @LOW_SPEED_PEDAL_BAND@
#define SHAPE_MIN_SPEED @SHAPE_MIN_SPEED@
#define STEADY_DEMAND @STEADY_DEMAND@
#define SWITCH_FIRM @SWITCH_FIRM@
#define N_ARGS 15   /* drive(t, state, v_target, time_to_target, path, memory, mp, road, cfg, k_us, dt,
                       delay_line, follow_rate, settings, coast) */
#define N_MEMORY 19
#define N_TABLES 9  /* PedalMap: ratios, drag_gain, drive_gain, drag_omega, drag_table, drag_slope,
                       torque_omega, torque_table, torque_slope */
#define CACHE 16    /* (settings, mp) pairs whose numbers are kept parsed */

/* libm through pointers the compiler cannot see through: Python calls these functions themselves, and GCC
 * would otherwise fold pow(a, 2.0) into a * a (not always glibc's pow's result) and sin, cos of one angle
 * into sincos */
static double (*volatile py_pow)(double, double) = pow;
static double (*volatile py_sin)(double) = sin;
static double (*volatile py_cos)(double) = cos;
static double (*volatile py_atan)(double) = atan;
static double (*volatile py_tanh)(double) = tanh;

static PyObject *py_drive;
static PyTypeObject *Controls_T, *Memory_T, *Actuation_T, *DrivePath_T, *Gains_T;
static PyObject *n_xs, *n_ys, *n_s, *n_heading, *n_curvature, *n_s0, *n_h, *n_max_steer, *n_blend_speed,
    *n_blend_width, *n_mass, *n_lr, *n_wheelbase, *n_brake_force, *n_grade;

typedef struct { double *v; Py_ssize_t n; } Table;
typedef struct {
    PyObject *settings, *mp;  /* owned: their identity is the key */
    /* DriveSettings */
    double preview_time, steer_rate, d, band, filter_time, time_constant, hold_speed, throttle_rate, brake_rate;
    /* GainValues */
    double kp, ki, integral_limit, lon_hold_speed, hold_brake, max_jerk, hard_brake, coast_band, pedal_band,
        switch_error;
    int has_jerk;
    /* LateralConstants */
    double k_integral, lat_limit, rear_slip, lr_plus_d, wheelbase, k_heading, k_offset, soft_speed, k_yaw_damping,
        max_steer, integral_zone;
    /* PedalMap */
    double pm_mass, aero, rolling_weight, weight, rw;
    Table tables[N_TABLES];
    /* ModelParams */
    double mp_max_steer, blend_speed, blend_width, mp_mass, mp_lr, mp_wheelbase, mp_brake_force;
} Consts;
static Consts cache[CACHE];
static int next_slot;

/* ---- reading Python values; 0 means "not the C's case" (no Python error is left set) ---- */
static int num(PyObject *o, double *out) {
    if (!PyFloat_Check(o)) return 0;
    *out = PyFloat_AS_DOUBLE(o);
    return 1;
}
static int attr_num(PyObject *o, PyObject *name, double *out) {
    PyObject *v = PyObject_GetAttr(o, name);
    if (!v) { PyErr_Clear(); return 0; }
    int ok = num(v, out);
    Py_DECREF(v);
    return ok;
}
static int tuple_nums(PyObject *t, Py_ssize_t n, double **out) {
    if (!PyTuple_Check(t) || PyTuple_GET_SIZE(t) != n) return 0;
    for (Py_ssize_t i = 0; i < n; i++) if (!num(PyTuple_GET_ITEM(t, i), out[i])) return 0;
    return 1;
}
static int table(PyObject *t, Table *out) {
    if (!PyTuple_Check(t)) return 0;
    Py_ssize_t n = PyTuple_GET_SIZE(t);
    out->v = PyMem_Malloc((n ? n : 1) * sizeof(double));
    out->n = n;
    if (!out->v) return 0;
    for (Py_ssize_t i = 0; i < n; i++) if (!num(PyTuple_GET_ITEM(t, i), &out->v[i])) return 0;
    return 1;
}
static void release(Consts *c) {
    for (int i = 0; i < N_TABLES; i++) { PyMem_Free(c->tables[i].v); c->tables[i].v = NULL; }
    Py_CLEAR(c->settings); Py_CLEAR(c->mp);
}
/* a Python index into a table: negative from its end; 0 when out of range (IndexError) */
static int at(const Table *t, long i, double *out) {
    if (i < 0) i += (long)t->n;
    if (i < 0 || i >= (long)t->n) return 0;
    *out = t->v[i];
    return 1;
}

/* the numbers of (settings, mp), parsed once per pair (drive_settings' tuples are immutable) */
static Consts *consts(PyObject *settings, PyObject *mp) {
    for (int i = 0; i < CACHE; i++) if (cache[i].settings == settings && cache[i].mp == mp) return &cache[i];
    if (!PyTuple_Check(settings) || PyTuple_GET_SIZE(settings) != 13) return NULL;
    Consts *c = &cache[next_slot];
    next_slot = (next_slot + 1) % CACHE;
    release(c);
    PyObject **s = &PyTuple_GET_ITEM(settings, 0);
    double *head[] = {&c->preview_time, &c->steer_rate, &c->d, &c->band, &c->filter_time, &c->time_constant,
                      &c->hold_speed, &c->throttle_rate, &c->brake_rate};
    for (int i = 0; i < 9; i++) if (!num(s[i], head[i])) return NULL;
    PyObject *g = s[9], *lat = s[11], *pm = s[12];
    if (Py_TYPE(g) != Gains_T || PyTuple_GET_SIZE(g) != 10) return NULL;  /* longitudinal_command: exactly GainValues */
    double *gains[] = {&c->kp, &c->ki, &c->integral_limit, &c->lon_hold_speed, &c->hold_brake};
    for (int i = 0; i < 5; i++) if (!num(PyTuple_GET_ITEM(g, i), gains[i])) return NULL;
    PyObject *jerk = PyTuple_GET_ITEM(g, 5);
    c->has_jerk = jerk != Py_None;
    if (c->has_jerk && !num(jerk, &c->max_jerk)) return NULL;
    double *gains2[] = {&c->hard_brake, &c->coast_band, &c->pedal_band, &c->switch_error};
    for (int i = 0; i < 4; i++) if (!num(PyTuple_GET_ITEM(g, 6 + i), gains2[i])) return NULL;
    double *lc[] = {&c->k_integral, &c->lat_limit, &c->rear_slip, &c->lr_plus_d, &c->wheelbase, &c->k_heading,
                    &c->k_offset, &c->soft_speed, &c->k_yaw_damping, &c->max_steer, &c->integral_zone};
    if (!tuple_nums(lat, 11, lc)) return NULL;
    if (!PyTuple_Check(pm) || PyTuple_GET_SIZE(pm) != 15) return NULL;
    double *pms[] = {&c->pm_mass, &c->aero, &c->rolling_weight, &c->weight};
    for (int i = 0; i < 4; i++) if (!num(PyTuple_GET_ITEM(pm, i), pms[i])) return NULL;
    if (!num(PyTuple_GET_ITEM(pm, 7), &c->rw)) return NULL;
    int slots[N_TABLES] = {4, 5, 6, 8, 9, 10, 11, 12, 13};
    for (int i = 0; i < N_TABLES; i++) if (!table(PyTuple_GET_ITEM(pm, slots[i]), &c->tables[i])) return NULL;
    PyObject *names[] = {n_max_steer, n_blend_speed, n_blend_width, n_mass, n_lr, n_wheelbase, n_brake_force};
    double *mps[] = {&c->mp_max_steer, &c->blend_speed, &c->blend_width, &c->mp_mass, &c->mp_lr, &c->mp_wheelbase,
                     &c->mp_brake_force};
    for (int i = 0; i < 7; i++) if (!attr_num(mp, names[i], mps[i])) return NULL;
    Py_INCREF(settings); Py_INCREF(mp);
    c->settings = settings; c->mp = mp;
    return c;
}

/* ---- the path (DrivePath: GridLine lookups, LanePath.project) ---- */
typedef struct { PyObject *xs, *ys, *s, *heading, *curvature; Py_ssize_t n; double s0, h; } Path;
static int item(PyObject *list, Py_ssize_t i, double *out) {  /* list[i] for 0 <= i (callers check the range) */
    PyObject *o = PyList_GET_ITEM(list, i);
    if (!PyFloat_CheckExact(o)) return 0;
    *out = PyFloat_AS_DOUBLE(o);
    return 1;
}
static void path_release(Path *p) {
    Py_CLEAR(p->xs); Py_CLEAR(p->ys); Py_CLEAR(p->s); Py_CLEAR(p->heading); Py_CLEAR(p->curvature);
}
/* the path's lists, owned until path_release (an attribute may be computed, not stored) */
static int path_lists(PyObject *path, Path *p) {
    PyObject **slots[] = {&p->xs, &p->ys, &p->s, &p->heading, &p->curvature};
    PyObject *names[] = {n_xs, n_ys, n_s, n_heading, n_curvature};
    for (int i = 0; i < 5; i++) {
        PyObject *v = PyObject_GetAttr(path, names[i]);
        if (!v) { PyErr_Clear(); return 0; }
        *slots[i] = v;
        if (!PyList_CheckExact(v)) return 0;
    }
    p->n = PyList_GET_SIZE(p->xs);
    return p->n >= 2 && PyList_GET_SIZE(p->ys) == p->n && PyList_GET_SIZE(p->s) == p->n
        && attr_num(path, n_s0, &p->s0) && attr_num(path, n_h, &p->h) && p->h != 0.0;
}
/* GridLine._grid */
static int grid(const Path *p, PyObject *values, double s, double *out) {
    Py_ssize_t n = PyList_GET_SIZE(values);
    if (n < 1) return 0;
    double g = (s - p->s0) / p->h;
    if (g <= 0.0) return item(values, 0, out);
    Py_ssize_t last = n - 1;
    if (g >= (double)last) return item(values, last, out);
    if (isnan(g)) return 0;  /* int(nan) */
    long i = (long)g;
    double a, b;
    if (!item(values, i, &a) || !item(values, i + 1, &b)) return 0;
    *out = a + (g - (double)i) * (b - a);
    return 1;
}
/* GridLine.node_hint */
static int node_hint(const Path *p, double s, long *out) {
    double g = (s - p->s0) / p->h;
    if (!isfinite(g)) return 0;  /* int() of inf or nan */
    long last = (long)p->n - 2;
    long i = g >= 4.0e18 ? last + 1 : g <= -4.0e18 ? 0 : (long)g;
    i = i > 0 ? i : 0;
    *out = i <= last ? i : last;
    return 1;
}
/* path._foot */
static int foot(const Path *p, long i, double x, double y, double *t) {
    double ax, ay, bx, by;
    if (!item(p->xs, i, &ax) || !item(p->ys, i, &ay) || !item(p->xs, i + 1, &bx) || !item(p->ys, i + 1, &by))
        return 0;
    double dx = bx - ax, dy = by - ay, den = dx * dx + dy * dy;
    if (den == 0.0) return 0;
    *t = ((x - ax) * dx + (y - ay) * dy) / den;
    return 1;
}
static int square(double a, double *out) {  /* a ** 2: float_pow's OverflowError on overflow (and on a subnormal) */
    *out = py_pow(fabs(a), 2.0);  /* float_pow: the power of |a| (its sign set after, for an odd power) */
    return !(isinf(*out) && isfinite(a)) && !(*out != 0.0 && fabs(*out) < DBL_MIN);
}
/* path._dist2 */
static int dist2(const Path *p, long i, double t, double x, double y, double *out) {
    double ax, ay, bx, by, u, v;
    if (!item(p->xs, i, &ax) || !item(p->ys, i, &ay) || !item(p->xs, i + 1, &bx) || !item(p->ys, i + 1, &by))
        return 0;
    if (!square(x - ax - t * (bx - ax), &u) || !square(y - ay - t * (by - ay), &v)) return 0;
    *out = u + v;
    return 1;
}
/* LanePath.project with a hint */
static int project(const Path *p, double x, double y, long hint, double *s_out, double *offset, long *segment) {
    long n = (long)p->n - 1;
    long i = hint < 0 ? 0 : hint >= n ? n - 1 : hint;
    long first = i;
    double ax, ay, bx, by, t;
    if (!item(p->xs, i, &ax) || !item(p->ys, i, &ay) || !item(p->xs, i + 1, &bx) || !item(p->ys, i + 1, &by))
        return 0;
    double dx = bx - ax, dy = by - ay, den = dx * dx + dy * dy;
    if (den == 0.0) return 0;
    t = ((x - ax) * dx + (y - ay) * dy) / den;
    if (t > 1.0) {
        while (i < n - 1) {
            double t_next;
            if (!foot(p, i + 1, x, y, &t_next)) return 0;
            if (t_next < 0.0) { t = 1.0; break; }
            i = i + 1; t = t_next;
            if (t <= 1.0) break;
        }
    } else if (t < 0.0) {
        while (i > 0) {
            double t_prev;
            if (!foot(p, i - 1, x, y, &t_prev)) return 0;
            if (t_prev > 1.0) { t = 0.0; break; }
            i = i - 1; t = t_prev;
            if (t >= 0.0) break;
        }
    }
    if (0.0 <= t && t <= 1.0 && ((t < 0.5 && i > 0) || (t >= 0.5 && i < n - 1))) {
        long k = t < 0.5 ? i - 1 : i + 1;
        double tk, dk, di;
        if (!foot(p, k, x, y, &tk)) return 0;
        if (0.0 <= tk && tk <= 1.0) {
            if (!dist2(p, k, tk, x, y, &dk) || !dist2(p, i, t, x, y, &di)) return 0;
            if (dk < di) { i = k; t = tk; }
        }
    }
    if (i != first) {
        if (!item(p->xs, i, &ax) || !item(p->ys, i, &ay) || !item(p->xs, i + 1, &bx) || !item(p->ys, i + 1, &by))
            return 0;
        dx = bx - ax; dy = by - ay;
    }
    double u, v, s0, s1;
    if (!square(x - ax - t * dx, &u) || !square(y - ay - t * dy, &v)) return 0;
    if (!item(p->s, i, &s0) || !item(p->s, i + 1, &s1)) return 0;
    *s_out = s0 + t * (s1 - s0);
    *offset = copysign(sqrt(u + v), dx * (y - ay) - dy * (x - ax));
    *segment = i;
    return 1;
}

/* CPython's math.remainder (Modules/mathmodule.c, m_remainder) for finite x and y != 0 */
static double remainder_py(double x, double y) {
    double absx = fabs(x), absy = fabs(y), m = fmod(absx, absy), c = absy - m, r;
    if (m < c) r = m;
    else if (m > c) r = -c;
    else r = m - 2.0 * fmod(0.5 * (absx - m), absy);
    return copysign(1.0, x) * r;
}

/* longitudinal.shaped_demand */
static double shaped_demand(double accel, double reach, double time_constant, double band, int *ok) {
    if (!(reach < time_constant)) return accel;
    double size = accel >= 0.0 ? accel : -accel;
    if (size >= 2.0 * band) return accel;
    if (time_constant == 0.0) { *ok = 0; return 0.0; }
    double k = reach / time_constant;
    double shaped = size <= band ? size * k : band * k + (size - band) * (2.0 - k);
    return accel >= 0.0 ? shaped : -shaped;
}

typedef struct { double throttle, brake, integral, accel; int braking; } Lon;
/* longitudinal.longitudinal_command with GainValues and a PedalMap (inverse.pedal_forces, pedals_for_force) */
static int longitudinal(const Consts *c, double v, double v_target, double accel_target, long gear, double integral,
                        double dt, double grade, double accel_before, int braking, int no_drive, double turn_drag,
                        Lon *out) {
    if (v_target <= c->lon_hold_speed && v <= c->lon_hold_speed) {
        *out = (Lon){0.0, c->hold_brake, 0.0, 0.0, 1};
        return 1;
    }
    double error = v_target - v;
    double ki_term = c->ki * integral;
    double accel = accel_target + c->kp * error + ki_term;
    if (c->has_jerk) {
        double step = c->max_jerk * (accel_target < -c->hard_brake ? 3.0 : 1.0) * dt;
        double change = accel - accel_before;
        accel = accel_before + (change < -step ? -step : change > step ? step : change);
    }
    if (!isfinite(grade)) return 0;  /* math.cos/sin of inf: ValueError (nan passes as nan) */
    double force = c->pm_mass * accel + c->aero * v * v + c->rolling_weight * py_cos(grade) + c->weight * py_sin(grade);
    double ratio, gd, gf, w0, t0, s0;
    const Table *T = c->tables;
    if (!at(&T[0], gear, &ratio) || c->rw == 0.0) return 0;
    double omega = ratio * v / c->rw;
    long i = k_bisect(T[3].v, (long)T[3].n, omega) - 1;
    if (!at(&T[1], gear, &gd) || !at(&T[4], i, &t0) || !at(&T[5], i, &s0) || !at(&T[3], i, &w0)) return 0;
    double drag = gd * (t0 + s0 * (omega - w0));
    i = k_bisect(T[6].v, (long)T[6].n, omega) - 1;
    if (!at(&T[2], gear, &gf) || !at(&T[7], i, &t0) || !at(&T[8], i, &s0) || !at(&T[6], i, &w0)) return 0;
    double full = gf * (t0 + s0 * (omega - w0));
    double mass = c->pm_mass;
    if (turn_drag != 0.0) force += turn_drag;  /* (nan is true, as in Python) */
    int coasting = 0;
    double slow = v < COAST_MIN_SPEED && c->pedal_band > 0.0 ? 1.0 - v / COAST_MIN_SPEED : 0.0;
    double band = mass * (c->pedal_band + LOW_SPEED_PEDAL_BAND * slow);
    if (no_drive && force >= -drag) coasting = 1;
    else if (braking) coasting = -drag <= force && force < band;
    else if (force < -drag) coasting = v > COAST_MIN_SPEED && force > -drag - mass * c->coast_band;
    double throttle = 0.0, brake = 0.0;
    if (!coasting) {
        if (force >= -drag) {
            double span = full + drag;
            throttle = span > 0.0 ? (force + drag) / span : 1.0;
        } else {
            if (c->mp_brake_force == 0.0) return 0;
            brake = (-force - drag) / c->mp_brake_force;
        }
    }
    if (brake > 0.0 && !braking) {
        if (force > -drag - mass * SWITCH_FIRM && v - v_target < c->switch_error) {
            throttle = 0.0; brake = 0.0; coasting = 1;
        }
    } else if (throttle > 0.0 && braking) {
        if (force < mass * SWITCH_FIRM - drag && v_target - v < c->switch_error) {
            throttle = 0.0; brake = 0.0; coasting = 1;
        }
    }
    int saturated = throttle > 1.0 || brake > 1.0;
    if (!saturated && !coasting && -STEADY_DEMAND < accel_target && accel_target < STEADY_DEMAND
            && fabs(ki_term + c->ki * error * dt) <= c->integral_limit)
        integral += error * dt;
    *out = (Lon){throttle < 1.0 ? throttle : 1.0, brake < 1.0 ? brake : 1.0, integral, accel,
                 brake > 0.0 || (braking && coasting)};
    return 1;
}

static PyObject *kept(PyObject *o) { Py_INCREF(o); return o; }

/* what drive() reads of its arguments, as C values */
typedef struct {
    double x, y, yaw, vx, yaw_rate, v_target, time_to_target, k_us, dt, grade;
    double lon_integral, lat_integral, throttle, brake, steer, s, accel_before, accel_ff;
    long gear, hint;
    int braking, curve_limited, follow_rate, coast;
} In;
static PyObject *drive_on(const Consts *c, const Path *p, PyObject **m, In in);

/* driver.drive: the Actuation, or NULL with no error set when it is not the C's case */
static PyObject *drive_c(PyObject *const *a) {
    PyObject *state = a[1], *path = a[4], *memory = a[5], *settings = a[13];
    if (settings == Py_None || a[11] != Py_None || !PyObject_TypeCheck(path, DrivePath_T)) return NULL;
    if (!PyTuple_Check(state) || PyTuple_GET_SIZE(state) != 7 || Py_TYPE(memory) != Memory_T
            || PyTuple_GET_SIZE(memory) != N_MEMORY)
        return NULL;
    PyObject **m = &PyTuple_GET_ITEM(memory, 0);
    if (m[7] != Py_None || !PyLong_CheckExact(m[5])) return NULL;  /* a lane change in progress; no hint */
    Consts *c = consts(settings, a[6]);
    if (!c) return NULL;
    In in;
    PyObject **st = &PyTuple_GET_ITEM(state, 0);
    if (!num(st[0], &in.x) || !num(st[1], &in.y) || !num(st[2], &in.yaw) || !num(st[3], &in.vx)
            || !num(st[5], &in.yaw_rate) || !PyLong_CheckExact(st[6]) || !num(a[2], &in.v_target)
            || !num(a[3], &in.time_to_target) || !num(a[9], &in.k_us) || !num(a[10], &in.dt))
        return NULL;
    in.gear = PyLong_AsLong(st[6]);
    if (in.gear == -1 && PyErr_Occurred()) { PyErr_Clear(); return NULL; }
    if (!attr_num(a[7], n_grade, &in.grade)) return NULL;
    if (!num(m[0], &in.lon_integral) || !num(m[1], &in.lat_integral) || !num(m[2], &in.throttle)
            || !num(m[3], &in.brake) || !num(m[4], &in.steer) || !num(m[6], &in.s) || !num(m[11], &in.accel_before)
            || !num(m[14], &in.accel_ff) || !PyBool_Check(m[13]))
        return NULL;
    in.hint = PyLong_AsLong(m[5]);
    if (in.hint == -1 && PyErr_Occurred()) { PyErr_Clear(); return NULL; }
    in.braking = m[13] == Py_True;
    in.curve_limited = PyObject_IsTrue(m[17]);
    in.follow_rate = PyObject_IsTrue(a[12]);
    in.coast = PyObject_IsTrue(a[14]);
    if (in.curve_limited < 0 || in.follow_rate < 0 || in.coast < 0) { PyErr_Clear(); return NULL; }
    Path p = {NULL, NULL, NULL, NULL, NULL, 0, 0.0, 0.0};
    PyObject *result = NULL;
    if (path_lists(path, &p) && node_hint(&p, in.s + in.vx * in.dt, &in.hint))
        result = drive_on(c, &p, m, in);
    path_release(&p);
    return result;
}

/* drive_c's arithmetic on what it read (NULL with no error: not the C's case) */
static PyObject *drive_on(const Consts *c, const Path *p, PyObject **m, In in) {
    double x = in.x, y = in.y, yaw = in.yaw, vx = in.vx, yaw_rate = in.yaw_rate, v_target = in.v_target,
        time_to_target = in.time_to_target, k_us = in.k_us, dt = in.dt, grade = in.grade,
        lon_integral = in.lon_integral, lat_integral = in.lat_integral, throttle = in.throttle, brake = in.brake,
        steer = in.steer, s, accel_before = in.accel_before, accel_ff = in.accel_ff;
    long gear = in.gear;
    int braking = in.braking, curve_limited = in.curve_limited, follow_rate = in.follow_rate, coast = in.coast;
    if (!isfinite(yaw)) return NULL;  /* math.cos/sin of inf: ValueError */
    double d = c->d, offset, heading, kappa;
    long segment;
    if (!project(p, x + d * py_cos(yaw), y + d * py_sin(yaw), in.hint, &s, &offset, &segment)) return NULL;
    double s_ahead = s + vx * c->preview_time;
    if (!grid(p, p->heading, s, &heading) || !grid(p, p->curvature, s_ahead, &kappa)) return NULL;
    double turned = yaw - heading;
    if (isinf(turned)) return NULL;  /* math.remainder(inf, .): ValueError */
    double heading_error = isnan(turned) ? turned : remainder_py(turned, 2.0 * M_PI);
    kappa = kappa + 0.0;
    /* lateral.lateral_command */
    double integral_term = c->k_integral * lat_integral;
    integral_term = integral_term < -c->lat_limit ? -c->lat_limit : integral_term > c->lat_limit ? c->lat_limit
        : integral_term;
    double steady_heading_error = -kappa * (c->lr_plus_d - c->rear_slip * vx * vx);
    double soft = fabs(vx) + c->soft_speed;
    if (soft == 0.0 || c->max_steer == 0.0) return NULL;
    double delta = py_atan(c->wheelbase * kappa) + k_us * vx * vx * kappa
        - c->k_heading * (heading_error - steady_heading_error) - py_atan(c->k_offset * offset / soft)
        - c->k_yaw_damping * (yaw_rate - vx * kappa) - integral_term;
    double steer_raw = delta / c->max_steer;
    double lat_integral_new = lat_integral;
    if (-1.0 < steer_raw && steer_raw < 1.0 && vx > c->soft_speed && fabs(offset) < c->integral_zone)
        lat_integral_new = lat_integral + offset * dt;
    double steer_wanted = steer_raw < -1.0 ? -1.0 : steer_raw > 1.0 ? 1.0 : steer_raw;
    /* the demand */
    double reach = time_to_target > dt ? time_to_target : dt;
    if (reach == 0.0) return NULL;
    double accel = (v_target - vx) / reach;
    if (c->filter_time > 0.0 && !curve_limited && !follow_rate) {
        double band = c->band;
        int small = -band < accel && accel < band && -band < accel_ff && accel_ff < band;
        if (vx > SHAPE_MIN_SPEED) {
            int ok = 1;
            accel = shaped_demand(accel, reach, c->time_constant, band, &ok);
            if (!ok) return NULL;
        }
        if (small) {
            double gain = dt / c->filter_time;
            accel = accel_ff + (accel - accel_ff) * (gain <= 1.0 ? gain : 1.0);
        }
    }
    double v_track = follow_rate && vx > c->hold_speed ? vx : v_target;
    double turn = 0.0;
    if (yaw_rate != 0.0) {  /* inverse.cornering_drag (body.blend_weight) */
        double delta_then = steer * c->mp_max_steer;
        if (c->blend_width == 0.0 || c->mp_wheelbase == 0.0 || !isfinite(delta_then)) return NULL;
        double w = 0.5 * (py_tanh((vx - c->blend_speed) * (1.0 / c->blend_width)) + 1.0);
        turn = w * c->mp_mass * vx * yaw_rate * c->mp_lr / c->mp_wheelbase * py_sin(delta_then);
    }
    Lon lon;
    if (!longitudinal(c, vx, v_track, accel, gear, lon_integral, dt, grade, accel_before, braking, coast, turn, &lon))
        return NULL;
    /* rate limits */
    double step = c->throttle_rate * dt, change = lon.throttle - throttle;
    throttle = throttle + (change < -step ? -step : change > step ? step : change);
    step = c->brake_rate * dt; change = lon.brake - brake;
    brake = brake + (change < -step ? -step : change > step ? step : change);
    step = c->steer_rate * dt; change = steer_wanted - steer;
    steer = steer + (change < -step ? -step : change > step ? step : change);
    PyObject *th = PyFloat_FromDouble(throttle), *br = PyFloat_FromDouble(brake), *sr = PyFloat_FromDouble(steer);
    PyObject *mem[N_MEMORY] = {
        PyFloat_FromDouble(lon.integral), PyFloat_FromDouble(lat_integral_new), th, br, sr,
        PyLong_FromLong(segment), PyFloat_FromDouble(s), kept(m[7]), kept(m[8]), kept(m[9]), kept(m[10]),
        PyFloat_FromDouble(lon.accel), kept(m[12]), kept(lon.braking ? Py_True : Py_False), PyFloat_FromDouble(accel),
        kept(m[15]), kept(m[16]), kept(m[17]), kept(m[18])};
    Py_XINCREF(th); Py_XINCREF(br); Py_XINCREF(sr);
    PyObject *controls_items[3] = {th, br, sr};
    PyObject *out[3] = {k_new(Controls_T, controls_items, 3), k_new(Memory_T, mem, N_MEMORY),
                        PyFloat_FromDouble(offset)};
    PyObject *result = k_new(Actuation_T, out, 3);
    return result ? result : (PyErr_Occurred() ? NULL : PyErr_NoMemory());
}

static PyObject *drive(PyObject *self, PyObject *const *args, size_t nargsf, PyObject *kwnames) {
    Py_ssize_t nargs = PyVectorcall_NARGS(nargsf);
    if (!py_drive) {
        PyErr_SetString(PyExc_RuntimeError, "the C drive's types are not bound (_bind)");
        return NULL;
    }
    if (nargs == N_ARGS && kwnames == NULL) {
        PyObject *result = drive_c(args);
        if (result || PyErr_Occurred()) return result;
    }
    return PyObject_Vectorcall(py_drive, args, nargsf, kwnames);  /* the Python's case, or its exception */
}

static PyObject *bind(PyObject *self, PyObject *const *a, Py_ssize_t nargs) {
    if (nargs != 6 || !PyCallable_Check(a[0])) {
        PyErr_SetString(PyExc_TypeError, "_bind(drive, Controls, DriverMemory, Actuation, DrivePath, GainValues)");
        return NULL;
    }
    for (int i = 1; i < 6; i++) if (!PyType_Check(a[i])) {
        PyErr_SetString(PyExc_TypeError, "_bind: five types after drive");
        return NULL;
    }
    PyObject **slots[] = {&py_drive, (PyObject **)&Controls_T, (PyObject **)&Memory_T, (PyObject **)&Actuation_T,
                          (PyObject **)&DrivePath_T, (PyObject **)&Gains_T};
    for (int i = 0; i < 6; i++) { Py_INCREF(a[i]); Py_XSETREF(*slots[i], a[i]); }
    for (int i = 0; i < CACHE; i++) release(&cache[i]);  /* new types: parse again */
    Py_RETURN_NONE;
}

static PyMethodDef methods[] = {
    {"drive", (PyCFunction)(void (*)(void))drive, METH_FASTCALL | METH_KEYWORDS, "driver.drive, in C"},
    {"_bind", (PyCFunction)(void (*)(void))bind, METH_FASTCALL,
     "_bind(drive, Controls, DriverMemory, Actuation, DrivePath, GainValues)"},
    {NULL, NULL, 0, NULL}
};
static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "@MODULE@", NULL, -1, methods};
PyMODINIT_FUNC PyInit_@MODULE@(void) {
    PyObject **names[] = {&n_xs, &n_ys, &n_s, &n_heading, &n_curvature, &n_s0, &n_h, &n_max_steer, &n_blend_speed,
                          &n_blend_width, &n_mass, &n_lr, &n_wheelbase, &n_brake_force, &n_grade};
    const char *text[] = {"xs", "ys", "s", "_heading", "_curvature", "_s0", "_h", "max_steer", "blend_speed",
                          "blend_width", "mass", "lr", "wheelbase", "brake_force", "grade"};
    for (int i = 0; i < 15; i++) if (!(*names[i] = PyUnicode_InternFromString(text[i]))) return NULL;
    return PyModule_Create(&module);
}
