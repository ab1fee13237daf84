/* _world_dynamics: the vehicle models' right-hand sides and the RK4 hold, compiled
 * (world/core/dynamics.py is the documentation and the Python face of every function here).
 *
 * rhs(kind, t, x, u, p, out)      out <- f(t, x, u, p), the model `kind` (dynamics.POINT_MASS ..)
 * hold(kind, t, x, u, p, h, n, out)  out <- x after n classical RK4 steps of h with u held
 * surfaces(x, p, d, held)         the UAV autopilot's saturated outputs, d (N, 4), held (N, 2)
 * defect(kind, t, x, u_old, u_new, p)  max |f(t, x, u_new) - f(t, x, u_old)| over every
 *                                 element (NaN if one is): the sampled hold's drift
 * uav_velocity(x, u0, out)        the UAV's ground velocity (N, 3) from x (N, 16), trim u0
 * configure(offsets)              the UAV parameter vector's block offsets, in the order of
 *                                 dynamics._UAV_BLOCKS (world.core.uav.VECTOR_LAYOUT's)
 *
 * x (N, n_state), u (N, n_input), out: C-contiguous float64 buffers; p the model's parameter
 * vector (Params.vector()); the UAV's u may also be (N, 3), its third column the autopilot's
 * pitch reference theta_d [rad] (two columns: theta_d = 0, level flight). Plain IEEE double arithmetic (-ffp-contract=off, no fast-math):
 * the hold does, element by element, what world.core.integrate.rk4_step does with rhs().
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>

enum { POINT_MASS, FIRST_ORDER, SPEED_HEADING, HCW, RELATIVE_TWO_BODY, L2_LINEAR, CRTBP, UAV,
       N_KINDS };

/* UAV parameter vector blocks (configure) */
enum { A_LON, B_LON, A_LAT, B_LAT, K1_LON, K2_LON, K1_LAT, K2_LAT, LO, HI, VMAX, U0, N_BLOCKS };
static Py_ssize_t OFF[N_BLOCKS];
static int CONFIGURED = 0;

typedef struct {
    Py_ssize_t n, m, k; /* agents, state columns, input columns */
} Dims;

static double wrap(double a)
{
    /* (a + pi) % (2 pi) - pi with Python's float modulo (the sign of the divisor) */
    const double w = 2.0 * M_PI;
    double r = fmod(a + M_PI, w);
    if (r != 0.0) {
        if (r < 0.0)
            r += w;
    } else {
        r = copysign(0.0, w);
    }
    return r - M_PI;
}

static double clip(double a, double lo, double hi) { return fmin(fmax(a, lo), hi); }

static double dot(const double *p, Py_ssize_t at, int row, int n, const double *xi, int k0)
{
    double s = 0.0;
    for (int k = 0; k < n; k++)
        s += p[at + row * n + k] * xi[k0 + k];
    return s;
}

/* Eq. 7.12 for one UAV, saturated: d[0:2] = [delta_e, delta_t], d[2:4] = [delta_a, delta_r] */
static void autopilot(const double *xi, const double *p, double d[4], int *held_lon,
                      int *held_lat)
{
    *held_lon = *held_lat = 0;
    for (int r = 0; r < 2; r++) {
        double raw = -dot(p, OFF[K1_LON], r, 4, xi, 3) - dot(p, OFF[K2_LON], r, 2, xi, 12);
        d[r] = clip(raw, p[OFF[LO] + r], p[OFF[HI] + r]);
        *held_lon = *held_lon || d[r] != raw;
        raw = -dot(p, OFF[K1_LAT], r, 5, xi, 7) - dot(p, OFF[K2_LAT], r, 2, xi, 14);
        d[2 + r] = clip(raw, p[OFF[LO] + 2 + r], p[OFF[HI] + 2 + r]);
        *held_lat = *held_lat || d[2 + r] != raw;
    }
}

/* a UAV's ground velocity from its state (position rows of Eqs. 7.1-7.2): x' = (u0 + u)
   cos psi - v sin psi, y' = (u0 + u) sin psi + v cos psi, h' = u0 theta - w */
static void uav_ground_velocity(const double *xi, double u0, double o[3])
{
    double speed = u0 + xi[3], c = cos(xi[11]), s = sin(xi[11]), v = xi[7];
    o[0] = speed * c - v * s;
    o[1] = speed * s + v * c;
    o[2] = u0 * xi[6] - xi[4];
}

static void rhs_row(int kind, const double *xi, const double *ui, int k, const double *p,
                    double *o)
{
    switch (kind) {
    case POINT_MASS: /* Eqs. 3.1-3.2 */
        for (int k = 0; k < 3; k++) {
            o[k] = xi[3 + k];
            o[3 + k] = ui[k] / p[0];
        }
        break;
    case FIRST_ORDER: /* Eq. 3.3 */
        for (int k = 0; k < 3; k++)
            o[k] = ui[k];
        break;
    case SPEED_HEADING: { /* Eq. 5.23 with its rate limits */
        double V = xi[3], psi = xi[4];
        o[0] = V * cos(psi);
        o[1] = V * sin(psi);
        o[2] = 0.0;
        o[3] = clip(-p[0] * (V - ui[0]), -p[2], p[2]);
        o[4] = clip(-p[1] * wrap(psi - ui[1]), -p[3], p[3]);
        break;
    }
    case HCW: { /* Eqs. 6.9-6.11 with control */
        double m = p[0], w = p[1];
        for (int k = 0; k < 3; k++)
            o[k] = xi[3 + k];
        o[3] = 2 * w * xi[4] + 3 * w * w * xi[0] + ui[0] / m;
        o[4] = -2 * w * xi[3] + ui[1] / m;
        o[5] = -w * w * xi[2] + ui[2] / m;
        break;
    }
    case RELATIVE_TWO_BODY: { /* Eq. 6.8 in the rotating Hill frame */
        double m = p[0], w = p[1], mu = p[2], R = p[3];
        double X = xi[0], Y = xi[1], Z = xi[2];
        double rc = hypot(hypot(R + X, Y), Z), rc3 = rc * rc * rc;
        for (int k = 0; k < 3; k++)
            o[k] = xi[3 + k];
        o[3] = 2 * w * xi[4] + w * w * X - mu * (R + X) / rc3 + mu / (R * R) + ui[0] / m;
        o[4] = -2 * w * xi[3] + w * w * Y - mu * Y / rc3 + ui[1] / m;
        o[5] = -mu * Z / rc3 + ui[2] / m;
        break;
    }
    case L2_LINEAR: { /* Eqs. 6.47-6.49 with control */
        double m = p[0], w = p[1], mu2 = p[2];
        for (int k = 0; k < 3; k++)
            o[k] = xi[3 + k];
        o[3] = 2 * w * xi[4] + (w * w + 2 * mu2) * xi[0] + ui[0] / m;
        o[4] = -2 * w * xi[3] - (mu2 - w * w) * xi[1] + ui[1] / m;
        o[5] = -mu2 * xi[2] + ui[2] / m;
        break;
    }
    case CRTBP: { /* Eqs. 6.42-6.46 about L2 */
        double m = p[0], w = p[1], X_L2 = p[3], D_S = p[4], D_E = p[5], mu_S = p[6], mu_E = p[7];
        double X = X_L2 + xi[0], Y = xi[1], Z = xi[2];
        double rS = hypot(hypot(X - D_S, Y), Z), rE = hypot(hypot(X + D_E, Y), Z);
        double rS3 = rS * rS * rS, rE3 = rE * rE * rE;
        for (int k = 0; k < 3; k++)
            o[k] = xi[3 + k];
        o[3] = (2 * w * xi[4] + w * w * X - mu_S * (X - D_S) / rS3 - mu_E * (X + D_E) / rE3
                + ui[0] / m);
        o[4] = -2 * w * xi[3] + w * w * Y - mu_S * Y / rS3 - mu_E * Y / rE3 + ui[1] / m;
        o[5] = -mu_S * Z / rS3 - mu_E * Z / rE3 + ui[2] / m;
        break;
    }
    default: { /* UAV: Eqs. 7.1-7.12 */
        double d[4];
        int held_lon, held_lat;
        double u0 = p[OFF[U0]];
        autopilot(xi, p, d, &held_lon, &held_lat);
        for (int r = 0; r < 4; r++) /* Eq. 7.1 */
            o[3 + r] = (dot(p, OFF[A_LON], r, 4, xi, 3)
                        + (p[OFF[B_LON] + 2 * r] * d[0] + p[OFF[B_LON] + 2 * r + 1] * d[1]));
        for (int r = 0; r < 5; r++) /* Eq. 7.2 */
            o[7 + r] = (dot(p, OFF[A_LAT], r, 5, xi, 7)
                        + (p[OFF[B_LAT] + 2 * r] * d[2] + p[OFF[B_LAT] + 2 * r + 1] * d[3]));
        double psi = xi[11];
        uav_ground_velocity(xi, u0, o);
        /* the servo's errors (Eq. 7.7); a group's integrators hold while its surfaces are
           at a limit (anti-windup, world.core.uav) */
        if (held_lon) {
            o[12] = o[13] = 0.0;
        } else {
            o[12] = xi[3] - (fmin(ui[0], p[OFF[VMAX]]) - u0);
            o[13] = xi[6] - (k > 2 ? ui[2] : 0.0); /* theta_d: 0 (level), or the third input */
        }
        if (held_lat) {
            o[14] = o[15] = 0.0;
        } else {
            o[14] = xi[10];
            o[15] = wrap(psi - ui[1]);
        }
    }
    }
}

static void rhs_all(int kind, const Dims *D, const double *x, const double *u, const double *p,
                    double *out)
{
    for (Py_ssize_t i = 0; i < D->n; i++)
        rhs_row(kind, x + i * D->m, u + i * D->k, (int)D->k, p, out + i * D->m);
}

/* ---------------------------------------------------------------------------------- */
/* arguments */

static int get(PyObject *obj, Py_buffer *b, int writable, const char *what)
{
    int flags = PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | (writable ? PyBUF_WRITABLE : 0);
    if (PyObject_GetBuffer(obj, b, flags) < 0)
        return 0;
    if (b->itemsize != 8 || b->format == NULL || strcmp(b->format, "d") != 0) {
        PyErr_Format(PyExc_TypeError, "%s must be float64", what);
        PyBuffer_Release(b);
        return 0;
    }
    return 1;
}

/* x (N, m), u (N, k) and out (N, m): the dims, checked */
static int dims(int kind, Py_buffer *x, Py_buffer *u, Py_buffer *out, Dims *D)
{
    static const int N_STATE[N_KINDS] = {6, 3, 5, 6, 6, 6, 6, 16};
    static const int N_INPUT[N_KINDS] = {3, 3, 2, 3, 3, 3, 3, 2};
    if (kind < 0 || kind >= N_KINDS) {
        PyErr_Format(PyExc_ValueError, "unknown model kind %d", kind);
        return 0;
    }
    if (kind == UAV && !CONFIGURED) {
        PyErr_SetString(PyExc_RuntimeError, "the UAV's vector layout is not configured");
        return 0;
    }
    if (x->ndim != 2 || x->shape[1] != N_STATE[kind] || u->ndim != 2
        || u->shape[0] != x->shape[0]
        || (u->shape[1] != N_INPUT[kind] && !(kind == UAV && u->shape[1] == 3))
        || out->ndim != 2 || out->shape[0] != x->shape[0] || out->shape[1] != x->shape[1]) {
        PyErr_SetString(PyExc_ValueError, "x, u and out do not match the model's shapes");
        return 0;
    }
    D->n = x->shape[0];
    D->m = x->shape[1];
    D->k = u->shape[1];
    return 1;
}

/* n buffers of objs, float64, the last n_writable writable, named by names: all acquired
   (1), or none, with the error set (0) */
static int get_all(int n, PyObject **objs, Py_buffer *bufs, int n_writable, const char **names)
{
    for (int i = 0; i < n; i++)
        if (!get(objs[i], &bufs[i], i >= n - n_writable, names[i])) {
            while (i-- > 0)
                PyBuffer_Release(&bufs[i]);
            return 0;
        }
    return 1;
}

static void release_all(int n, Py_buffer *bufs)
{
    for (int i = 0; i < n; i++)
        PyBuffer_Release(&bufs[i]);
}

/* x, u, p and out of rhs() and hold(), acquired (bufs[0..3]) and their shapes checked */
static int model_args(int kind, PyObject **objs, Py_buffer *bufs, Dims *D)
{
    static const char *names[4] = {"x", "u", "p", "out"};
    if (!get_all(4, objs, bufs, 1, names))
        return 0;
    if (!dims(kind, &bufs[0], &bufs[1], &bufs[3], D)) {
        release_all(4, bufs);
        return 0;
    }
    return 1;
}

/* (kind, t, four arrays): the arguments of rhs and defect */
static int kind_t_arrays(PyObject *args, int *kind, double *t, PyObject **o)
{
    return PyArg_ParseTuple(args, "idOOOO", kind, t, &o[0], &o[1], &o[2], &o[3]);
}

static PyObject *py_rhs(PyObject *self, PyObject *args)
{
    int kind;
    double t;
    PyObject *o[4];
    Py_buffer b[4];
    Dims D;
    if (!kind_t_arrays(args, &kind, &t, o) || !model_args(kind, o, b, &D))
        return NULL;
    rhs_all(kind, &D, b[0].buf, b[1].buf, b[2].buf, b[3].buf);
    release_all(4, b);
    Py_RETURN_NONE;
}

/* n classical RK4 steps of h from t with u held: integrate.rk4_step's operations */
/* (the models are autonomous: t is the step's start, for the signature's sake) */
static int rk4_hold(int kind, const Dims *D, double t, const double *x0, const double *u,
                    const double *p, double h, long n, double *x)
{
    Py_ssize_t size = D->n * D->m;
    double *k = malloc(sizeof(double) * (size_t)(5 * size + 1));
    if (k == NULL)
        return 0;
    double *k1 = k, *k2 = k + size, *k3 = k + 2 * size, *k4 = k + 3 * size, *y = k + 4 * size;
    memcpy(x, x0, sizeof(double) * (size_t)size);
    for (long s = 0; s < n; s++) {
        rhs_all(kind, D, x, u, p, k1);
        for (Py_ssize_t q = 0; q < size; q++)
            y[q] = x[q] + (0.5 * h) * k1[q];
        rhs_all(kind, D, y, u, p, k2);
        for (Py_ssize_t q = 0; q < size; q++)
            y[q] = x[q] + (0.5 * h) * k2[q];
        rhs_all(kind, D, y, u, p, k3);
        for (Py_ssize_t q = 0; q < size; q++)
            y[q] = x[q] + h * k3[q];
        rhs_all(kind, D, y, u, p, k4);
        for (Py_ssize_t q = 0; q < size; q++)
            x[q] = x[q] + (h / 6.0) * (k1[q] + 2.0 * k2[q] + 2.0 * k3[q] + k4[q]);
    }
    free(k);
    return 1;
}

static PyObject *py_hold(PyObject *self, PyObject *args)
{
    int kind, ok;
    double t, h;
    long n;
    PyObject *o[4];
    Py_buffer b[4];
    Dims D;
    if (!PyArg_ParseTuple(args, "idOOOdlO", &kind, &t, &o[0], &o[1], &o[2], &h, &n, &o[3])
        || !model_args(kind, o, b, &D))
        return NULL;
    Py_BEGIN_ALLOW_THREADS
    ok = rk4_hold(kind, &D, t, b[0].buf, b[1].buf, b[2].buf, h, n, b[3].buf);
    Py_END_ALLOW_THREADS
    release_all(4, b);
    if (!ok)
        return PyErr_NoMemory();
    Py_RETURN_NONE;
}

static PyObject *py_surfaces(PyObject *self, PyObject *args)
{
    static const char *names[4] = {"x", "p", "d", "held"};
    PyObject *o[4];
    Py_buffer b[4];
    if (!PyArg_ParseTuple(args, "OOOO", &o[0], &o[1], &o[2], &o[3]))
        return NULL;
    if (!CONFIGURED) {
        PyErr_SetString(PyExc_RuntimeError, "the UAV's vector layout is not configured");
        return NULL;
    }
    if (!get_all(4, o, b, 2, names))
        return NULL;
    Py_buffer *x = &b[0], *d = &b[2], *held = &b[3];
    if (!(x->ndim == 2 && x->shape[1] == 16 && d->ndim == 2 && d->shape[0] == x->shape[0]
          && d->shape[1] == 4 && held->ndim == 2 && held->shape[0] == x->shape[0]
          && held->shape[1] == 2)) {
        release_all(4, b);
        PyErr_SetString(PyExc_ValueError, "x (N, 16), d (N, 4) and held (N, 2) expected");
        return NULL;
    }
    const double *xs = x->buf;
    double *ds = d->buf, *hs = held->buf;
    for (Py_ssize_t i = 0; i < x->shape[0]; i++) {
        int lon, lat;
        autopilot(xs + 16 * i, b[1].buf, ds + 4 * i, &lon, &lat);
        hs[2 * i] = lon;
        hs[2 * i + 1] = lat;
    }
    release_all(4, b);
    Py_RETURN_NONE;
}

static PyObject *py_defect(PyObject *self, PyObject *args)
{
    static const char *names[4] = {"x", "u_old", "u_new", "p"};
    int kind;
    double t;
    PyObject *o[4];
    Py_buffer b[4];
    Dims D;
    if (!kind_t_arrays(args, &kind, &t, o) || !get_all(4, o, b, 0, names))
        return NULL;
    /* the shapes as rhs's: x (N, m), u (N, k), an output like x */
    if (!dims(kind, &b[0], &b[1], &b[0], &D) || !dims(kind, &b[0], &b[2], &b[0], &D)) {
        release_all(4, b);
        return NULL;
    }
    double *f_old = malloc(sizeof(double) * (size_t)(D.n * D.m + 1));
    double *f_new = malloc(sizeof(double) * (size_t)(D.n * D.m + 1));
    double worst = 0.0;
    if (f_old && f_new) {
        rhs_all(kind, &D, b[0].buf, b[1].buf, b[3].buf, f_old);
        rhs_all(kind, &D, b[0].buf, b[2].buf, b[3].buf, f_new);
        for (Py_ssize_t i = 0; i < D.n * D.m; i++) {
            double d = fabs(f_new[i] - f_old[i]);
            if (isnan(d)) {
                worst = d;
                break;
            }
            if (d > worst)
                worst = d;
        }
    }
    int ok = f_old && f_new;
    free(f_old);
    free(f_new);
    release_all(4, b);
    if (!ok)
        return PyErr_NoMemory();
    return PyFloat_FromDouble(worst);
}

static PyObject *py_uav_velocity(PyObject *self, PyObject *args)
{
    static const char *names[2] = {"x", "out"};
    PyObject *o[2];
    Py_buffer b[2];
    double u0;
    if (!PyArg_ParseTuple(args, "OdO", &o[0], &u0, &o[1]) || !get_all(2, o, b, 1, names))
        return NULL;
    if (!(b[0].ndim == 2 && b[0].shape[1] == 16 && b[1].ndim == 2
          && b[1].shape[0] == b[0].shape[0] && b[1].shape[1] == 3)) {
        release_all(2, b);
        PyErr_SetString(PyExc_ValueError, "x (N, 16) and out (N, 3) expected");
        return NULL;
    }
    const double *x = b[0].buf;
    double *v = b[1].buf;
    for (Py_ssize_t i = 0; i < b[0].shape[0]; i++, x += 16, v += 3)
        uav_ground_velocity(x, u0, v);
    release_all(2, b);
    Py_RETURN_NONE;
}

static PyObject *py_configure(PyObject *self, PyObject *offsets)
{
    PyObject *seq = PySequence_Fast(offsets, "offsets must be a sequence of ints");
    if (seq == NULL)
        return NULL;
    if (PySequence_Fast_GET_SIZE(seq) != N_BLOCKS) {
        Py_DECREF(seq);
        PyErr_Format(PyExc_ValueError, "%d offsets expected", N_BLOCKS);
        return NULL;
    }
    for (int b = 0; b < N_BLOCKS; b++) {
        Py_ssize_t v = PyLong_AsSsize_t(PySequence_Fast_GET_ITEM(seq, b));
        if (v == -1 && PyErr_Occurred()) {
            Py_DECREF(seq);
            return NULL;
        }
        OFF[b] = v;
    }
    Py_DECREF(seq);
    CONFIGURED = 1;
    Py_RETURN_NONE;
}

static PyMethodDef methods[] = {
    {"rhs", py_rhs, METH_VARARGS, "rhs(kind, t, x, u, p, out): out <- f(t, x, u, p)"},
    {"hold", py_hold, METH_VARARGS,
     "hold(kind, t, x, u, p, h, n, out): out <- x after n RK4 steps of h with u held"},
    {"surfaces", py_surfaces, METH_VARARGS,
     "surfaces(x, p, d, held): the UAV autopilot's saturated outputs"},
    {"defect", py_defect, METH_VARARGS,
     "defect(kind, t, x, u_old, u_new, p): max |f(x, u_new) - f(x, u_old)|"},
    {"uav_velocity", py_uav_velocity, METH_VARARGS,
     "uav_velocity(x, u0, out): out <- the UAV's ground velocity"},
    {"configure", py_configure, METH_O, "configure(offsets): the UAV vector's block offsets"},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_world_dynamics",
                                    "Vehicle models and the RK4 hold (world.core.dynamics).", -1,
                                    methods};

PyMODINIT_FUNC PyInit__world_dynamics(void) { return PyModule_Create(&module); }
