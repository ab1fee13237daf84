/* _agent_native: an agent process's per-message path, compiled (see agent/native.py).
 *
 * sense(payload, own_id, pair) decodes a `sense` message (swarm_protocol.messages, schema 2)
 * for the well-formed case only and computes the pair force of agent.core.pairwise's flat
 * kernel (pair_force_flat: the same IEEE double operations in the same order; compiled
 * with -ffp-contract=off, no fast-math). Anything that is not plainly right (another
 * encoding, a field missing, twice or unknown, out of range, NaN, ids not ascending, the
 * agent's own id among them or not on the message, trailing bytes) returns None: the
 * Python decoder then accepts it or refuses it and says why. It reads the payload through
 * bounds-checked cursors only, and creates no Python object before it has accepted it.
 *
 * command(tick, id, u, formation) encodes a `command` (mode "law", no MAVLink frame) to
 * the bytes swarm_protocol.messages.encode gives (msgpack-python's smallest encodings).
 *
 * The schema is the Python one's: configure(schema), which agent/native.py calls at import,
 * gives the field names, the type names, the array keys and the limits, from
 * swarm_protocol's definitions; it refuses a schema whose fields' kinds are not the ones
 * this code reads (a field added, removed, moved or retyped in Python: the agents then take
 * the Python path and say why). Until configured, sense() declines everything.
 *
 * swarm(pos, vel, pair, out) is the same pair force for every agent of a small swarm over all
 * the others (the batch simulator's sampled control, which thus computes what the agents
 * would). guidance(pos, f_pair, t, law, out) is the speed and heading guidance of a UAV swarm
 * on the bounded ring (SpeedHeading.command with BoundedRing), for the same reason.
 *
 * All are checked against the Python code they stand for: tests/test_native.py on generated
 * and mangled messages, and agent/native.py on generated cases each time it enables them.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdint.h>
#include <string.h>

/* the schema's constants (configure): */
static int64_t SCHEMA_VERSION = -1; /* swarm_protocol.codec.SCHEMA_VERSION */
static int64_t MAX_ID = 0;          /* codec.MAX_ID */
static int64_t INT_LIMIT = 0;       /* the "int" kind's range is [-INT_LIMIT, INT_LIMIT] */
static int64_t MAX_BYTES = 0;       /* codec.MAX_BYTES */
static double EXP_FLOOR = 0.0;      /* agent.core.pairwise._EXP_FLOOR */
static int CONFIGURED = 0;

#define NAME_MAX 31 /* a name put with one fixstr byte */
typedef char Name[NAME_MAX + 1];
static Name SENSE_TYPE, COMMAND_TYPE, SHAPE_KEY, DATA_KEY, LAW_MODE, V_KEY, TYPE_KEY;

#if !defined(__BYTE_ORDER__) || __BYTE_ORDER__ != __ORDER_LITTLE_ENDIAN__
#define HOT_LITTLE_ENDIAN 0 /* the wire's arrays are little-endian: sense() always declines */
#else
#define HOT_LITTLE_ENDIAN 1
#endif

typedef struct {
    const unsigned char *p, *end;
} Cursor;

static int take(Cursor *c, Py_ssize_t n, const unsigned char **out)
{
    if (n < 0 || c->end - c->p < n)
        return 0;
    *out = c->p;
    c->p += n;
    return 1;
}

static int big_endian(Cursor *c, int n, uint64_t *out)
{
    const unsigned char *b;
    uint64_t v = 0;
    if (!take(c, n, &b))
        return 0;
    for (int i = 0; i < n; i++)
        v = (v << 8) | b[i];
    *out = v;
    return 1;
}

/* an integer in any msgpack encoding, within [lo, hi] */
static int read_int(Cursor *c, int64_t lo, int64_t hi, int64_t *out)
{
    const unsigned char *b;
    uint64_t u;
    int64_t v;
    if (!take(c, 1, &b))
        return 0;
    unsigned t = b[0];
    if (t <= 0x7f)
        v = (int64_t)t;
    else if (t >= 0xe0)
        v = (int64_t)(int8_t)t;
    else if (t >= 0xcc && t <= 0xcf) { /* uint 8/16/32/64 */
        if (!big_endian(c, 1 << (t - 0xcc), &u) || u > (uint64_t)INT64_MAX)
            return 0;
        v = (int64_t)u;
    }
    else if (t >= 0xd0 && t <= 0xd3) { /* int 8/16/32/64 */
        int n = 1 << (t - 0xd0);
        if (!big_endian(c, n, &u))
            return 0;
        if (n == 1)
            v = (int8_t)u;
        else if (n == 2)
            v = (int16_t)u;
        else if (n == 4)
            v = (int32_t)u;
        else
            v = (int64_t)u;
    }
    else
        return 0;
    if (v < lo || v > hi)
        return 0;
    *out = v;
    return 1;
}

/* a str (is_str) or a bin: where its bytes are, and how many */
static int read_raw(Cursor *c, int is_str, const unsigned char **s, Py_ssize_t *n)
{
    const unsigned char *b;
    uint64_t len;
    if (!take(c, 1, &b))
        return 0;
    unsigned t = b[0], first = is_str ? 0xd9 : 0xc4; /* str 8/16/32, bin 8/16/32 */
    if (is_str && t >= 0xa0 && t <= 0xbf)
        len = t - 0xa0;
    else if (t >= first && t <= first + 2) {
        if (!big_endian(c, 1 << (t - first), &len))
            return 0;
    }
    else
        return 0;
    if (len > (uint64_t)(c->end - c->p))
        return 0;
    *n = (Py_ssize_t)len;
    return take(c, (Py_ssize_t)len, s);
}

static int read_str(Cursor *c, const unsigned char **s, Py_ssize_t *n)
{
    return read_raw(c, 1, s, n);
}

static int read_bin(Cursor *c, const unsigned char **s, Py_ssize_t *n)
{
    return read_raw(c, 0, s, n);
}

static int read_container(Cursor *c, unsigned fix, unsigned first16, uint64_t *n)
{
    const unsigned char *b;
    if (!take(c, 1, &b))
        return 0;
    unsigned t = b[0];
    if (t >= fix && t <= fix + 15) {
        *n = t - fix;
        return 1;
    }
    if (t == first16 || t == first16 + 1)
        return big_endian(c, t == first16 ? 2 : 4, n);
    return 0;
}

static int read_float(Cursor *c, double *out)
{
    const unsigned char *b;
    uint64_t u;
    if (!take(c, 1, &b) || b[0] != 0xcb || !big_endian(c, 8, &u))
        return 0;
    memcpy(out, &u, 8);
    return isfinite(*out);
}

static int is(const unsigned char *s, Py_ssize_t n, const char *name)
{
    return (size_t)n == strlen(name) && memcmp(s, name, (size_t)n) == 0;
}

static double f8(const unsigned char *data, Py_ssize_t i)
{
    double v;
    memcpy(&v, data + 8 * i, 8);
    return v;
}

static int64_t i8(const unsigned char *data, Py_ssize_t i)
{
    int64_t v;
    memcpy(&v, data + 8 * i, 8);
    return v;
}

/* an array {shape, data}: `dims` dimensions, the last `cols` wide when dims == 2 (the first
 * then free), or `want0` long when dims == 1 and want0 >= 0; *rows the first dimension */
static int read_array(Cursor *c, int dims, int64_t want0, int64_t cols, int is_float,
                      const unsigned char **data, int64_t *rows)
{
    uint64_t n, ndim;
    const unsigned char *k;
    Py_ssize_t kn, dn = -1;
    int64_t shape[2] = {0, 0};
    int have_shape = 0;
    *data = NULL;
    if (!read_container(c, 0x80, 0xde, &n) || n != 2)
        return 0;
    for (int e = 0; e < 2; e++) {
        if (!read_str(c, &k, &kn))
            return 0;
        if (is(k, kn, SHAPE_KEY) && !have_shape) {
            if (!read_container(c, 0x90, 0xdc, &ndim) || ndim != (uint64_t)dims)
                return 0;
            for (int i = 0; i < dims; i++)
                if (!read_int(c, 0, MAX_ID, &shape[i]))
                    return 0;
            have_shape = 1;
        }
        else if (is(k, kn, DATA_KEY) && *data == NULL) {
            if (!read_bin(c, data, &dn))
                return 0;
        }
        else
            return 0;
    }
    if (dims == 1 && want0 >= 0 && shape[0] != want0)
        return 0;
    if (dims == 2 && shape[1] != cols)
        return 0;
    int64_t count = dims == 2 ? shape[0] * cols : shape[0]; /* < 2**31 * 3: no overflow */
    if ((int64_t)dn != 8 * count)
        return 0;
    for (int64_t i = 0; i < count; i++) {
        if (is_float ? !isfinite(f8(*data, i)) : (i8(*data, i) < 0 || i8(*data, i) > MAX_ID))
            return 0;
    }
    *rows = shape[0];
    return 1;
}

/* a sense message's fields, in Sense.FIELDS's order after v and type; the names are the
 * schema's, the kinds the ones read here (configure checks the schema has them) */
enum { F_V, F_TYPE, F_TICK, F_T, F_TNOW, F_ID, F_POS, F_VEL, F_IDS, F_NPOS, F_NVEL, F_FORM,
       N_FIELDS };
static Name FIELD_NAMES[N_FIELDS];
static const char *SENSE_KINDS[N_FIELDS - 2] = {
    "int", "float", "float", "id", "array<f8>[3]", "array<f8>[3]", "array<i8>[?]",
    "array<f8>[?,3]", "array<f8>[?,3]", "int"};
/* a command's fields, in Command.FIELDS's order */
enum { C_TICK, C_ID, C_U, C_MODE, C_FORM, C_MAV, N_CMD };
static Name CMD_NAMES[N_CMD];
static const char *CMD_KINDS[N_CMD] = {"int", "id", "array<f8>[?]", "choice", "int", "bytes"};

typedef struct {
    int64_t tick, id, formation, k;
    double t, t_now;
    const unsigned char *pos, *vel, *ids, *npos, *nvel;
} SenseMsg;

static int parse_sense(const unsigned char *buf, Py_ssize_t len, SenseMsg *m)
{
    Cursor c = {buf, buf + len};
    uint64_t n;
    int seen[N_FIELDS] = {0};
    int64_t version, rows, k_pos = -1, k_vel = -1;
    const unsigned char *key;
    Py_ssize_t kn;
    if (!HOT_LITTLE_ENDIAN || !CONFIGURED || len > MAX_BYTES || !read_container(&c, 0x80, 0xde, &n)
        || n != N_FIELDS)
        return 0;
    m->k = -1;
    for (uint64_t e = 0; e < n; e++) {
        int f;
        if (!read_str(&c, &key, &kn))
            return 0;
        for (f = 0; f < N_FIELDS && !is(key, kn, FIELD_NAMES[f]); f++)
            ;
        if (f == N_FIELDS || seen[f])
            return 0;
        seen[f] = 1;
        int ok;
        switch (f) {
        case F_V:
            ok = read_int(&c, SCHEMA_VERSION, SCHEMA_VERSION, &version);
            break;
        case F_TYPE: {
            const unsigned char *s;
            Py_ssize_t sn;
            ok = read_str(&c, &s, &sn) && is(s, sn, SENSE_TYPE);
            break;
        }
        case F_TICK:
            ok = read_int(&c, -INT_LIMIT, INT_LIMIT, &m->tick);
            break;
        case F_FORM:
            ok = read_int(&c, -INT_LIMIT, INT_LIMIT, &m->formation);
            break;
        case F_ID:
            ok = read_int(&c, 0, MAX_ID, &m->id);
            break;
        case F_T:
            ok = read_float(&c, &m->t);
            break;
        case F_TNOW:
            ok = read_float(&c, &m->t_now);
            break;
        case F_POS:
            ok = read_array(&c, 1, 3, 0, 1, &m->pos, &rows);
            break;
        case F_VEL:
            ok = read_array(&c, 1, 3, 0, 1, &m->vel, &rows);
            break;
        case F_IDS:
            ok = read_array(&c, 1, -1, 0, 0, &m->ids, &m->k);
            break;
        case F_NPOS:
            ok = read_array(&c, 2, 0, 3, 1, &m->npos, &k_pos);
            break;
        default: /* F_NVEL */
            ok = read_array(&c, 2, 0, 3, 1, &m->nvel, &k_vel);
            break;
        }
        if (!ok)
            return 0;
    }
    if (c.p != c.end || k_pos != m->k || k_vel != m->k) /* every field is there (n == 12) */
        return 0;
    for (int64_t q = 0; q < m->k; q++) { /* Sense.check: ascending, not the agent itself */
        if (i8(m->ids, q) == m->id || (q > 0 && i8(m->ids, q - 1) >= i8(m->ids, q)))
            return 0;
    }
    return 1;
}

typedef struct {
    double ar, aa, co, zr2, lr, la, lo;
    int att, ali;
} Pair;

/* one pair's weight w (the force on the first agent is w * (dx, dy, dz)) from the
 * separation d = first - second and dot = (v_first - v_second) . d: _exponentials and
 * _weights on one element */
static double pair_weight(const Pair *p, double dx, double dy, double dz, double dot)
{
    double r2 = dx * dx + dy * dy + dz * dz;
    double d = sqrt(r2);
    double x, er, ea = 0.0, eo = 0.0, w;
    x = d / -p->lr; /* max(x, _EXP_FLOOR) as Python takes it: x unless the floor is more */
    er = exp(EXP_FLOOR > x ? EXP_FLOOR : x);
    if (p->att) {
        x = d / -p->la;
        ea = exp(EXP_FLOOR > x ? EXP_FLOOR : x);
    }
    if (p->ali) {
        x = d / -p->lo;
        eo = exp(EXP_FLOOR > x ? EXP_FLOOR : x);
    }
    if (r2 > 0.0 && r2 <= p->zr2) {
        w = p->ar * er;
        if (p->att)
            w = w - p->aa * ea;
        w = w / d;
        if (p->ali)
            w = w - p->co * eo * dot / r2;
    }
    else
        w = 0.0;
    return w;
}

/* pair_force_flat: _list_geometry, the exponentials, _weights, _agent_accumulate, over the
 * k rows (positions npos, velocities nvel, (k, 3) read by at()) of the agent's neighbours
 * but row `skip` (the agent itself in a swarm's rows; -1: none), split where Python's
 * bisect_left splits them at the agent's own id: S_low (rows before `split`), then S_high */
typedef double (*Reader)(const void *, Py_ssize_t);

static void accumulate(const Pair *p, const double own[3], const double vel[3], int64_t k,
                       Reader at, const void *npos, const void *nvel, int64_t split,
                       int64_t skip, double f[3])
{
    double lx = 0.0, ly = 0.0, lz = 0.0, hx = 0.0, hy = 0.0, hz = 0.0;
    for (int64_t q = 0; q < k; q++) {
        if (q == skip)
            continue;
        double dx = own[0] - at(npos, 3 * q), dy = own[1] - at(npos, 3 * q + 1),
               dz = own[2] - at(npos, 3 * q + 2);
        double dot = 0.0;
        if (p->ali)
            dot = (vel[0] - at(nvel, 3 * q)) * dx + (vel[1] - at(nvel, 3 * q + 1)) * dy
                  + (vel[2] - at(nvel, 3 * q + 2)) * dz;
        double w = pair_weight(p, dx, dy, dz, dot);
        double ax = w * dx, ay = w * dy, az = w * dz;
        if (q < split) {
            lx += ax;
            ly += ay;
            lz += az;
        }
        else {
            hx += ax;
            hy += ay;
            hz += az;
        }
    }
    f[0] = lx + hx;
    f[1] = ly + hy;
    f[2] = lz + hz;
}

static double wire_at(const void *data, Py_ssize_t i) { return f8(data, i); }

static void pair_force(const SenseMsg *m, const Pair *p, const double own[3],
                       const double vel[3], double f[3])
{
    int64_t split = 0;
    while (split < m->k && i8(m->ids, split) < m->id)
        split++;
    accumulate(p, own, vel, m->k, wire_at, m->npos, m->nvel, split, -1, f);
}

static int read_pair(PyObject *t, Pair *p)
{
    if (!PyTuple_Check(t) || PyTuple_GET_SIZE(t) != 9) {
        PyErr_SetString(PyExc_TypeError, "pair: a tuple (ar, aa, co, zr2, Lr, La, Lo, att, ali)");
        return 0;
    }
    double *v[7] = {&p->ar, &p->aa, &p->co, &p->zr2, &p->lr, &p->la, &p->lo};
    for (int i = 0; i < 7; i++) {
        *v[i] = PyFloat_AsDouble(PyTuple_GET_ITEM(t, i));
        if (*v[i] == -1.0 && PyErr_Occurred())
            return 0;
    }
    p->att = PyObject_IsTrue(PyTuple_GET_ITEM(t, 7));
    p->ali = PyObject_IsTrue(PyTuple_GET_ITEM(t, 8));
    return p->att >= 0 && p->ali >= 0;
}

static PyObject *triple(const double v[3])
{
    return Py_BuildValue("(ddd)", v[0], v[1], v[2]);
}

static double native_at(const void *data, Py_ssize_t i) { return ((const double *)data)[i]; }

static int rows3(PyObject *obj, Py_buffer *b, int writable, const char *what)
{
    if (PyObject_GetBuffer(obj, b, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT
                           | (writable ? PyBUF_WRITABLE : 0)) < 0)
        return 0;
    if (b->ndim != 2 || b->shape[1] != 3 || b->itemsize != 8 || strcmp(b->format, "d") != 0) {
        PyErr_Format(PyExc_ValueError, "%s: a C-contiguous float64 (N, 3) array", what);
        PyBuffer_Release(b);
        return 0;
    }
    return 1;
}

/* swarm(pos, vel, pair, out): every agent's pair_force_flat over every other agent, rows in
 * ascending id order (pos, vel, out (N, 3) float64; vel None without alignment): out[i] is
 * what agent i computes from a sense message that holds the others */
static PyObject *hot_swarm(PyObject *self, PyObject *args)
{
    PyObject *pos_o, *vel_o, *pair_t, *out_o;
    Pair pair;
    Py_buffer pb, vb, ob;
    if (!PyArg_ParseTuple(args, "OOOO", &pos_o, &vel_o, &pair_t, &out_o)
        || !read_pair(pair_t, &pair))
        return NULL;
    if (!CONFIGURED) {
        PyErr_SetString(PyExc_RuntimeError, "swarm: not configured");
        return NULL;
    }
    if (!rows3(pos_o, &pb, 0, "pos"))
        return NULL;
    int has_vel = vel_o != Py_None;
    if (has_vel && !rows3(vel_o, &vb, 0, "vel")) {
        PyBuffer_Release(&pb);
        return NULL;
    }
    if (!rows3(out_o, &ob, 1, "out")) {
        PyBuffer_Release(&pb);
        if (has_vel)
            PyBuffer_Release(&vb);
        return NULL;
    }
    Py_ssize_t n = pb.shape[0];
    if ((has_vel && vb.shape[0] != n) || ob.shape[0] != n || (pair.ali && !has_vel)) {
        PyErr_SetString(PyExc_ValueError, "swarm: pos, vel and out must have the same rows "
                        "(vel is needed with alignment)");
    }
    else {
        const double *x = pb.buf, *v = has_vel ? vb.buf : NULL;
        double *f = ob.buf, zero[3] = {0.0, 0.0, 0.0};
        for (Py_ssize_t i = 0; i < n; i++)
            accumulate(&pair, x + 3 * i, v ? v + 3 * i : zero, n, native_at, x, v, i, i,
                       f + 3 * i);
    }
    PyBuffer_Release(&pb);
    PyBuffer_Release(&ob);
    if (has_vel)
        PyBuffer_Release(&vb);
    if (PyErr_Occurred())
        return NULL;
    Py_RETURN_NONE;
}

/* guidance(pos, f_pair, t, law, out): agent.core.control.SpeedHeading.command with the
 * bounded ring (agent.core.steering.BoundedRing) for every row, the same operations in the
 * same order: x_n = x - u_c t; s = hypot(x_n, y) - r; g = -(Ch s / sqrt(s^2 + 1)
 * - 2 mu Ce / Le s e^(-s^2 / Le)); v = g (x_n, y) / rho + f_pair, + u_c along x (Eqs.
 * 5.4-5.6, 5.18-5.19); out = (min(hypot(v), V_max), atan2(v_y, v_x)) (Eqs. 5.20-5.21).
 * law = (u_c, V_max, Ch, r, mu, Ce, Le); pos, f_pair (N, 3), out (N, 2) float64. */
static PyObject *hot_guidance(PyObject *self, PyObject *args)
{
    PyObject *pos_o, *f_o, *out_o;
    double t, c[7];
    Py_buffer pb, fb, ob;
    if (!PyArg_ParseTuple(args, "OOd(ddddddd)O", &pos_o, &f_o, &t, &c[0], &c[1], &c[2], &c[3],
                          &c[4], &c[5], &c[6], &out_o))
        return NULL;
    double u_c = c[0], v_max = c[1], ch = c[2], r = c[3], mu = c[4], ce = c[5], le = c[6];
    if (!rows3(pos_o, &pb, 0, "pos"))
        return NULL;
    if (!rows3(f_o, &fb, 0, "f_pair")) {
        PyBuffer_Release(&pb);
        return NULL;
    }
    if (PyObject_GetBuffer(out_o, &ob, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | PyBUF_WRITABLE) < 0) {
        PyBuffer_Release(&pb);
        PyBuffer_Release(&fb);
        return NULL;
    }
    Py_ssize_t n = pb.shape[0];
    if (ob.ndim != 2 || ob.shape[0] != n || ob.shape[1] != 2 || ob.itemsize != 8
        || strcmp(ob.format, "d") != 0 || fb.shape[0] != n) {
        PyErr_SetString(PyExc_ValueError, "guidance: pos, f_pair (N, 3) and out (N, 2) float64");
    }
    else {
        const double *x = pb.buf, *f = fb.buf;
        double *o = ob.buf, drift = u_c * t, k = 2.0 * mu * ce / le;
        int exponential = mu * ce != 0.0;
        for (Py_ssize_t i = 0; i < n; i++, x += 3, f += 3, o += 2) {
            double xn = x[0] - drift, y = x[1];
            double rho = hypot(xn, y), s = rho - r;
            double d = ch * s / sqrt(s * s + 1.0);
            if (exponential)
                d = d - k * s * exp(-s * s / le);
            double g = -d, ex = 0.0, ey = 0.0;
            if (rho > 0.0) { /* the unit radial vector, 0 at the axis (steering.base._unit) */
                ex = xn / rho;
                ey = y / rho;
            }
            double vx = g * ex + f[0] + u_c, vy = g * ey + f[1];
            double speed = hypot(vx, vy);
            o[0] = (speed <= v_max || isnan(speed)) ? speed : v_max; /* np.minimum */
            o[1] = atan2(vy, vx);
        }
    }
    PyBuffer_Release(&pb);
    PyBuffer_Release(&fb);
    PyBuffer_Release(&ob);
    if (PyErr_Occurred())
        return NULL;
    Py_RETURN_NONE;
}

static PyObject *hot_sense(PyObject *self, PyObject *args)
{
    Py_buffer buf;
    long long own_id;
    PyObject *pair_t;
    Pair pair;
    SenseMsg m;
    if (!PyArg_ParseTuple(args, "y*LO", &buf, &own_id, &pair_t))
        return NULL;
    if (!read_pair(pair_t, &pair)) {
        PyBuffer_Release(&buf);
        return NULL;
    }
    int ok = parse_sense(buf.buf, buf.len, &m) && m.id == own_id;
    if (!ok) {
        PyBuffer_Release(&buf);
        Py_RETURN_NONE;
    }
    double pos[3], vel[3], f[3];
    for (int i = 0; i < 3; i++) {
        pos[i] = f8(m.pos, i);
        vel[i] = f8(m.vel, i);
    }
    pair_force(&m, &pair, pos, vel, f);
    PyBuffer_Release(&buf);
    return Py_BuildValue("(LddLNNN)", (long long)m.tick, m.t, m.t_now, (long long)m.formation,
                         triple(pos), triple(vel), triple(f));
}

/* msgpack-python's encodings of an int (the smallest that holds it) */
static unsigned char *put_int(unsigned char *o, int64_t v)
{
    uint64_t u = (uint64_t)v;
    int n;
    if (v >= 0 && v <= 0x7f) {
        *o++ = (unsigned char)v;
        return o;
    }
    if (v < 0 && v >= -32) {
        *o++ = (unsigned char)(int8_t)v;
        return o;
    }
    if (v >= 0) {
        n = v <= 0xff ? 1 : v <= 0xffff ? 2 : v <= 0xffffffffLL ? 4 : 8;
        *o++ = (unsigned char)(n == 1 ? 0xcc : n == 2 ? 0xcd : n == 4 ? 0xce : 0xcf);
    }
    else {
        n = v >= -128 ? 1 : v >= -32768 ? 2 : v >= -2147483648LL ? 4 : 8;
        *o++ = (unsigned char)(n == 1 ? 0xd0 : n == 2 ? 0xd1 : n == 4 ? 0xd2 : 0xd3);
    }
    for (int i = n - 1; i >= 0; i--)
        *o++ = (unsigned char)(u >> (8 * i));
    return o;
}

static unsigned char *put_str(unsigned char *o, const char *s)
{
    size_t n = strlen(s); /* our field names and values: all under 32 bytes */
    *o++ = (unsigned char)(0xa0 | n);
    memcpy(o, s, n);
    return o + n;
}

static PyObject *hot_command(PyObject *self, PyObject *args)
{
    long long tick, id, formation;
    PyObject *u;
    if (!PyArg_ParseTuple(args, "LLOL", &tick, &id, &u, &formation))
        return NULL;
    if (!CONFIGURED) {
        PyErr_SetString(PyExc_RuntimeError, "command: configure() first");
        return NULL;
    }
    if (!PyTuple_Check(u) || PyTuple_GET_SIZE(u) > 15) {
        PyErr_SetString(PyExc_TypeError, "u: a tuple of at most 15 floats");
        return NULL;
    }
    Py_ssize_t n = PyTuple_GET_SIZE(u);
    unsigned char out[512], *o = out; /* 10 names of at most 32 bytes, 15 doubles, ints */
    *o++ = 0x88; /* a map of 8: v, type, the six fields (to_wire's order) */
    o = put_str(o, V_KEY);
    o = put_int(o, SCHEMA_VERSION);
    o = put_str(o, TYPE_KEY);
    o = put_str(o, COMMAND_TYPE);
    o = put_str(o, CMD_NAMES[C_TICK]);
    o = put_int(o, tick);
    o = put_str(o, CMD_NAMES[C_ID]);
    o = put_int(o, id);
    o = put_str(o, CMD_NAMES[C_U]);
    *o++ = 0x82;
    o = put_str(o, SHAPE_KEY);
    *o++ = 0x91;
    o = put_int(o, n);
    o = put_str(o, DATA_KEY);
    *o++ = 0xc4; /* bin 8 */
    *o++ = (unsigned char)(8 * n);
    for (Py_ssize_t i = 0; i < n; i++) {
        double v = PyFloat_AsDouble(PyTuple_GET_ITEM(u, i));
        if (v == -1.0 && PyErr_Occurred())
            return NULL;
        memcpy(o, &v, 8); /* little-endian, as struct.pack("<d") (sense() needs such a host) */
        o += 8;
    }
    o = put_str(o, CMD_NAMES[C_MODE]);
    o = put_str(o, LAW_MODE);
    o = put_str(o, CMD_NAMES[C_FORM]);
    o = put_int(o, formation);
    o = put_str(o, CMD_NAMES[C_MAV]);
    *o++ = 0xc4;
    *o++ = 0x00;
    return PyBytes_FromStringAndSize((const char *)out, o - out);
}

/* one str of the schema into a Name (at most NAME_MAX bytes of UTF-8) */
static int get_name(PyObject *schema, const char *key, Name out)
{
    PyObject *v = PyDict_GetItemString(schema, key);
    Py_ssize_t n;
    const char *s = v != NULL && PyUnicode_Check(v) ? PyUnicode_AsUTF8AndSize(v, &n) : NULL;
    if (s == NULL || n > NAME_MAX) {
        PyErr_Format(PyExc_ValueError, "schema: %s: a str of at most %d bytes", key, NAME_MAX);
        return 0;
    }
    memcpy(out, s, n + 1);
    return 1;
}

static int get_int(PyObject *schema, const char *key, int64_t *out)
{
    PyObject *v = PyDict_GetItemString(schema, key);
    if (v == NULL || !PyLong_Check(v)) {
        PyErr_Format(PyExc_ValueError, "schema: %s: an int", key);
        return 0;
    }
    *out = PyLong_AsLongLong(v);
    return !PyErr_Occurred();
}

/* the (name, kind) pairs of a message's fields: each kind the one this code reads */
static int get_fields(PyObject *schema, const char *key, int n, const char **kinds, Name *names)
{
    PyObject *v = PyDict_GetItemString(schema, key);
    if (v == NULL || !PyTuple_Check(v) || PyTuple_GET_SIZE(v) != n) {
        PyErr_Format(PyExc_ValueError, "schema: %s: the C path reads %d fields", key, n);
        return 0;
    }
    for (int i = 0; i < n; i++) {
        PyObject *f = PyTuple_GET_ITEM(v, i);
        const char *name, *kind;
        Py_ssize_t nn;
        if (!PyTuple_Check(f) || PyTuple_GET_SIZE(f) != 2
            || !PyUnicode_Check(PyTuple_GET_ITEM(f, 0)) || !PyUnicode_Check(PyTuple_GET_ITEM(f, 1))) {
            PyErr_Format(PyExc_ValueError, "schema: %s[%d]: a (name, kind) pair", key, i);
            return 0;
        }
        name = PyUnicode_AsUTF8AndSize(PyTuple_GET_ITEM(f, 0), &nn);
        kind = PyUnicode_AsUTF8(PyTuple_GET_ITEM(f, 1));
        if (name == NULL || kind == NULL)
            return 0;
        if (nn > NAME_MAX || strcmp(kind, kinds[i]) != 0) {
            PyErr_Format(PyExc_ValueError, "schema: %s[%d] (%s): kind %s; the C path reads %s",
                         key, i, name, kind, kinds[i]);
            return 0;
        }
        memcpy(names[i], name, nn + 1);
    }
    return 1;
}

static PyObject *hot_configure(PyObject *self, PyObject *schema)
{
    double floor;
    PyObject *ef;
    if (!PyDict_Check(schema)) {
        PyErr_SetString(PyExc_TypeError, "configure(schema): a dict");
        return NULL;
    }
    CONFIGURED = 0;
    ef = PyDict_GetItemString(schema, "exp_floor");
    floor = ef != NULL ? PyFloat_AsDouble(ef) : -1.0;
    if (ef == NULL || (floor == -1.0 && PyErr_Occurred())) {
        PyErr_Clear();
        PyErr_SetString(PyExc_ValueError, "schema: exp_floor: a float");
        return NULL;
    }
    if (!get_int(schema, "version", &SCHEMA_VERSION) || !get_int(schema, "max_id", &MAX_ID)
        || !get_int(schema, "int_limit", &INT_LIMIT) || !get_int(schema, "max_bytes", &MAX_BYTES)
        || !get_name(schema, "v_key", V_KEY) || !get_name(schema, "type_key", TYPE_KEY)
        || !get_name(schema, "sense_type", SENSE_TYPE)
        || !get_name(schema, "command_type", COMMAND_TYPE)
        || !get_name(schema, "shape_key", SHAPE_KEY) || !get_name(schema, "data_key", DATA_KEY)
        || !get_name(schema, "law_mode", LAW_MODE)
        || !get_fields(schema, "sense_fields", N_FIELDS - 2, SENSE_KINDS, FIELD_NAMES + 2)
        || !get_fields(schema, "command_fields", N_CMD, CMD_KINDS, CMD_NAMES))
        return NULL;
    memcpy(FIELD_NAMES[F_V], V_KEY, sizeof(Name));
    memcpy(FIELD_NAMES[F_TYPE], TYPE_KEY, sizeof(Name));
    EXP_FLOOR = floor;
    CONFIGURED = 1;
    Py_RETURN_NONE;
}

static PyMethodDef methods[] = {
    {"configure", hot_configure, METH_O,
     "configure(schema): the wire schema's names and limits (agent/native.py gives them)"},
    {"swarm", hot_swarm, METH_VARARGS,
     "swarm(pos, vel, pair, out): every agent's pair force over all the others"},
    {"guidance", hot_guidance, METH_VARARGS,
     "guidance(pos, f_pair, t, law, out): a UAV swarm's speed and heading (the bounded ring)"},
    {"sense", hot_sense, METH_VARARGS,
     "sense(payload, own_id, pair) -> (tick, t, t_now, formation, pos, vel, f_pair) or None"},
    {"command", hot_command, METH_VARARGS,
     "command(tick, id, u, formation) -> bytes: a law command, as encode() gives it"},
    {NULL, NULL, 0, NULL}};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_agent_native",
                                    "An agent's per-message path, compiled (agent/native.py).",
                                    -1, methods, NULL, NULL, NULL, NULL};

PyMODINIT_FUNC PyInit__agent_native(void)
{
    PyObject *m = PyModule_Create(&module);
    if (m != NULL && PyModule_AddIntConstant(m, "LITTLE_ENDIAN", HOT_LITTLE_ENDIAN) < 0) {
        Py_DECREF(m);
        return NULL;
    }
    return m;
}
