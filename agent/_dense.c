/* _agent_dense: the whole swarm's pair forces in one pass, vectorised (agent/core/pairwise.py,
 * pair_force_dense, is its documentation and its Python face).
 *
 * dense(pos, vel, k, out) -> (min |x_ij|^2, U^R)
 * near(pos, r2, pairs) -> count  the pairs closer than sqrt(r2) (a step's close-approach
 *                                 candidates, engine/approach.py)
 * minimize(P, d, theta)           each candidate pair's closest approach over the step
 *
 *   pos, vel (N, 3) float64 C-contiguous (vel may be None when alignment is off); k the
 *   constants (Cr/Lr, Ca/La, Co, Zr^2, 1/Lr, 1/La, 1/Lo, Cr, Ca); out (N, 3) the pair force on
 *   each agent, Eqs. 2.26, 3.5 and 4.19 over every pair within Zr (pairwise.py's formula);
 *   returns the smallest squared separation of any pair [m^2] and the pair potential
 *   sum_{i<j, |x_ij| <= Zr} Cr e^(-d/Lr) - Ca e^(-d/La) (Eq. 3.52's pair part).
 *
 * For the continuous law's right-hand side, where every evaluation counts: each pair is
 * visited once (F_ji = -F_ij), four pairs at a time in GCC/Clang vector types (AVX2 + FMA
 * where the CPU has them, chosen at load time; SSE2 otherwise), exp by a degree-13
 * polynomial after Cody-Waite reduction (relative error below 3e-16 on [-700, 0]). It is not
 * the bit-exact kernel the agents and the sampled mode share (pairwise.py's three passes):
 * it agrees with it to rounding (tests/test_pairwise.py), which is all an adaptive
 * integrator at rtol >= 1e-13 can see.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

typedef double v4 __attribute__((vector_size(32)));
typedef int64_t v4i __attribute__((vector_size(32)));

#if defined(__x86_64__) && defined(__GNUC__) && !defined(__clang__)
#define CLONES __attribute__((target_clones("arch=x86-64-v3", "default")))
#else
#define CLONES
#endif

static inline v4 splat(double a) { return (v4){a, a, a, a}; }
static inline v4 sel(v4i m, v4 a, v4 b) { return (v4)(((v4i)a & m) | ((v4i)b & ~m)); }

/* e^x for x <= 0, clamped at -700 (e^-700 = 1e-304, still normal; pairwise._EXP_FLOOR) */
static inline v4 vexp(v4 x)
{
    const double LN2_HI = 6.93147180369123816490e-01, LN2_LO = 1.90821492927058770002e-10;
    const double INV_LN2 = 1.44269504088896338700e+00, SHIFT = 6755399441055744.0; /* 1.5 2^52 */
    x = sel(x < -700.0, splat(-700.0), x);
    v4 t = x * INV_LN2 + SHIFT; /* the low bits of t hold n = round(x / ln 2) */
    v4 n = t - SHIFT;
    v4 r = (x - n * LN2_HI) - n * LN2_LO; /* |r| <= ln 2 / 2 */
    v4 p = r * (1.0 / 6227020800.0) + 1.0 / 479001600.0;
    p = p * r + 1.0 / 39916800.0;
    p = p * r + 1.0 / 3628800.0;
    p = p * r + 1.0 / 362880.0;
    p = p * r + 1.0 / 40320.0;
    p = p * r + 1.0 / 5040.0;
    p = p * r + 1.0 / 720.0;
    p = p * r + 1.0 / 120.0;
    p = p * r + 1.0 / 24.0;
    p = p * r + 1.0 / 6.0;
    p = p * r + 0.5;
    p = p * r + 1.0;
    p = p * r + 1.0;
    v4i b = ((v4i)t + 1023) << 52; /* 2^n */
    return p * (v4)b;
}

static inline v4 vsqrt(v4 q)
{
    v4 d;
    for (int k = 0; k < 4; k++)
        d[k] = __builtin_sqrt(q[k]);
    return d;
}

static inline v4 load(const double *a) { v4 v; memcpy(&v, a, sizeof v); return v; }
static inline void store(double *a, v4 v) { memcpy(a, &v, sizeof v); }

typedef struct {
    double ar, aa, co, zr2, ilr, ila, ilo, cr, ca;
    int att, ali;
} K;

/* s: SoA positions (3 rows of np, padded), sv velocities (or NULL), f/low: (3, np) */
CLONES
static void dense(Py_ssize_t n, Py_ssize_t np, const double *s, const double *sv, const K *k,
                  double *f, double *low, double *min_q, double *energy)
{
    const double *x = s, *y = s + np, *z = s + 2 * np;
    const double *vx = sv, *vy = sv ? sv + np : NULL, *vz = sv ? sv + 2 * np : NULL;
    double *lx = low, *ly = low + np, *lz = low + 2 * np;
    memset(low, 0, sizeof(double) * (size_t)(3 * np));
    v4 mq = splat(INFINITY), en = splat(0.0);
    for (Py_ssize_t i = 0; i < n; i++) {
        double xi = x[i], yi = y[i], zi = z[i];
        double ui = sv ? vx[i] : 0.0, wi = sv ? vy[i] : 0.0, ti = sv ? vz[i] : 0.0;
        v4 hx = splat(0.0), hy = splat(0.0), hz = splat(0.0);
        for (Py_ssize_t j = (i + 1) & ~(Py_ssize_t)3; j < n; j += 4) {
            v4i jj = {j, j + 1, j + 2, j + 3};
            v4i live = (jj > (int64_t)i) & (jj < (int64_t)n);
            v4 dx = xi - load(x + j), dy = yi - load(y + j), dz = zi - load(z + j);
            v4 q = dx * dx + dy * dy + dz * dz;
            v4i on = live & (q > 0.0) & (q <= k->zr2);
            v4 d = vsqrt(q);
            v4 er = vexp(-d * k->ilr);
            v4 w = k->ar * er;
            v4 u = k->cr * er;
            if (k->att) {
                v4 ea = vexp(-d * k->ila);
                w -= k->aa * ea;
                u -= k->ca * ea;
            }
            w = w / d;
            if (k->ali) {
                v4 dot = (ui - load(vx + j)) * dx + (wi - load(vy + j)) * dy
                         + (ti - load(vz + j)) * dz;
                w -= k->co * vexp(-d * k->ilo) * dot / q;
            }
            w = sel(on, w, splat(0.0));
            en += sel(live & (q <= k->zr2), u, splat(0.0));
            v4 lq = sel(live, q, splat(INFINITY));
            mq = sel(lq < mq, lq, mq);
            v4 ax = w * dx, ay = w * dy, az = w * dz;
            hx += ax;
            hy += ay;
            hz += az;
            store(lx + j, load(lx + j) - ax);
            store(ly + j, load(ly + j) - ay);
            store(lz + j, load(lz + j) - az);
        }
        f[i] = lx[i] + ((hx[0] + hx[1]) + (hx[2] + hx[3]));
        f[np + i] = ly[i] + ((hy[0] + hy[1]) + (hy[2] + hy[3]));
        f[2 * np + i] = lz[i] + ((hz[0] + hz[1]) + (hz[2] + hz[3]));
    }
    *min_q = fmin(fmin(mq[0], mq[1]), fmin(mq[2], mq[3]));
    *energy = (en[0] + en[1]) + (en[2] + en[3]);
}

static int get(PyObject *obj, Py_buffer *b, int writable, const char *what, Py_ssize_t n)
{
    int flags = PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | (writable ? PyBUF_WRITABLE : 0);
    if (PyObject_GetBuffer(obj, b, flags) < 0)
        return 0;
    if (b->itemsize != 8 || b->format == NULL || strcmp(b->format, "d") != 0 || b->ndim != 2
        || b->shape[1] != 3 || (n >= 0 && b->shape[0] != n)) {
        PyErr_Format(PyExc_ValueError, "%s must be a float64 (N, 3) array", what);
        PyBuffer_Release(b);
        return 0;
    }
    return 1;
}

/* (N, 3) rows -> (3, np) SoA, padded with zeros */
static void to_soa(const double *a, Py_ssize_t n, Py_ssize_t np, double *s)
{
    for (Py_ssize_t i = 0; i < n; i++)
        for (int c = 0; c < 3; c++)
            s[c * np + i] = a[3 * i + c];
    for (Py_ssize_t i = n; i < np; i++)
        for (int c = 0; c < 3; c++)
            s[c * np + i] = 0.0;
}

static PyObject *py_dense(PyObject *self, PyObject *args)
{
    PyObject *po, *vo, *ko, *oo;
    if (!PyArg_ParseTuple(args, "OOOO", &po, &vo, &ko, &oo))
        return NULL;
    K k;
    if (!PyArg_ParseTuple(ko, "ddddddddd", &k.ar, &k.aa, &k.co, &k.zr2, &k.ilr, &k.ila, &k.ilo,
                          &k.cr, &k.ca))
        return NULL;
    k.att = k.aa != 0.0 || k.ca != 0.0;
    k.ali = k.co != 0.0;
    Py_buffer pos, vel, out;
    if (!get(po, &pos, 0, "pos", -1))
        return NULL;
    Py_ssize_t n = pos.shape[0];
    int has_vel = vo != Py_None;
    if (k.ali && !has_vel) {
        PyBuffer_Release(&pos);
        PyErr_SetString(PyExc_ValueError, "the alignment term needs the velocities");
        return NULL;
    }
    if (has_vel && !get(vo, &vel, 0, "vel", n)) {
        PyBuffer_Release(&pos);
        return NULL;
    }
    if (!get(oo, &out, 1, "out", n)) {
        PyBuffer_Release(&pos);
        if (has_vel)
            PyBuffer_Release(&vel);
        return NULL;
    }
    Py_ssize_t np = (n + 3) & ~(Py_ssize_t)3;
    double *buf = malloc(sizeof(double) * (size_t)(12 * np + 4));
    double min_q = INFINITY, energy = 0.0;
    if (buf != NULL) {
        double *s = buf, *sv = buf + 3 * np, *f = buf + 6 * np, *low = buf + 9 * np;
        to_soa(pos.buf, n, np, s);
        if (has_vel)
            to_soa(vel.buf, n, np, sv);
        Py_BEGIN_ALLOW_THREADS
        dense(n, np, s, k.ali ? sv : NULL, &k, f, low, &min_q, &energy);
        Py_END_ALLOW_THREADS
        double *o = out.buf;
        for (Py_ssize_t i = 0; i < n; i++)
            for (int c = 0; c < 3; c++)
                o[3 * i + c] = f[c * np + i];
        free(buf);
    }
    PyBuffer_Release(&pos);
    if (has_vel)
        PyBuffer_Release(&vel);
    PyBuffer_Release(&out);
    if (buf == NULL)
        return PyErr_NoMemory();
    return Py_BuildValue("dd", min_q, energy);
}

/* near(pos, r2, pairs) -> count: the pairs (i < j) with |x_ij|^2 < r2, row-major, into pairs
   (K, 2) int64 (the first K of them; the count may be larger: then call again with more) */
static PyObject *py_near(PyObject *self, PyObject *args)
{
    PyObject *po, *qo;
    double r2;
    if (!PyArg_ParseTuple(args, "OdO", &po, &r2, &qo))
        return NULL;
    Py_buffer pos, pairs;
    if (!get(po, &pos, 0, "pos", -1))
        return NULL;
    if (PyObject_GetBuffer(qo, &pairs, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | PyBUF_WRITABLE) < 0) {
        PyBuffer_Release(&pos);
        return NULL;
    }
    if (pairs.itemsize != 8 || pairs.format == NULL || strchr("lq", pairs.format[0]) == NULL
        || pairs.format[1] != 0 || pairs.ndim != 2 || pairs.shape[1] != 2) {
        PyBuffer_Release(&pos);
        PyBuffer_Release(&pairs);
        PyErr_SetString(PyExc_ValueError, "pairs must be an int64 (K, 2) array");
        return NULL;
    }
    const double *a = pos.buf;
    int64_t *out = pairs.buf;
    Py_ssize_t n = pos.shape[0], cap = pairs.shape[0], count = 0;
    Py_BEGIN_ALLOW_THREADS
    for (Py_ssize_t i = 0; i < n; i++) {
        double xi = a[3 * i], yi = a[3 * i + 1], zi = a[3 * i + 2];
        for (Py_ssize_t j = i + 1; j < n; j++) {
            double dx = xi - a[3 * j], dy = yi - a[3 * j + 1], dz = zi - a[3 * j + 2];
            if (dx * dx + dy * dy + dz * dz < r2) {
                if (count < cap) {
                    out[2 * count] = i;
                    out[2 * count + 1] = j;
                }
                count++;
            }
        }
    }
    Py_END_ALLOW_THREADS
    PyBuffer_Release(&pos);
    PyBuffer_Release(&pairs);
    return PyLong_FromSsize_t(count);
}

/* minimize(P, d, theta): for each pair k, the smallest |sum_a theta^a P[a, k]| over theta in
   [0, 1] ((5, K, 3) float64: a pair's relative position along a step's dense output) into
   d[k] [m] and where, theta[k]: the squared separation (degree 8) on a grid of 17 points,
   the vertex of the parabola through the three about the best, three Newton iterations on
   its derivative inside the cells either side (engine/approach.py) */
#define GRID 16
static void minimize_one(const double *P, Py_ssize_t K, Py_ssize_t k, double *d, double *th)
{
    double c[9] = {0};
    for (int a = 0; a < 5; a++)
        for (int b = 0; b < 5; b++) {
            const double *pa = P + (a * K + k) * 3, *pb = P + (b * K + k) * 3;
            c[a + b] += pa[0] * pb[0] + pa[1] * pb[1] + pa[2] * pb[2];
        }
    double q[GRID + 1];
    int m = 0;
    for (int g = 0; g <= GRID; g++) {
        double t = (double)g / GRID, v = c[8];
        for (int e = 7; e >= 0; e--)
            v = v * t + c[e];
        q[g] = v;
        if (v < q[m])
            m = g;
    }
    double best = q[m], tb = (double)m / GRID;
    double lo = (double)(m > 0 ? m - 1 : 0) / GRID, hi = (double)(m < GRID ? m + 1 : GRID) / GRID;
    int mid = m < 1 ? 1 : (m > GRID - 1 ? GRID - 1 : m);
    double curv = q[mid - 1] - 2.0 * q[mid] + q[mid + 1];
    double t = (double)mid / GRID + (curv > 0 ? 0.5 * (q[mid - 1] - q[mid + 1]) / curv / GRID : 0);
    t = fmin(fmax(t, lo), hi);
    for (int it = 0; it < 3; it++) {
        double d1 = 8 * c[8], d2 = 56 * c[8];
        for (int e = 7; e >= 1; e--)
            d1 = d1 * t + e * c[e];
        for (int e = 7; e >= 2; e--)
            d2 = d2 * t + e * (e - 1) * c[e];
        if (d2 > 0)
            t = fmin(fmax(t - d1 / d2, lo), hi);
    }
    double v = c[8];
    for (int e = 7; e >= 0; e--)
        v = v * t + c[e];
    if (v < best) {
        best = v;
        tb = t;
    }
    d[k] = sqrt(fmax(best, 0.0));
    th[k] = tb;
}

static PyObject *py_minimize(PyObject *self, PyObject *args)
{
    PyObject *po, *dobj, *tobj;
    if (!PyArg_ParseTuple(args, "OOO", &po, &dobj, &tobj))
        return NULL;
    Py_buffer P, d, th;
    int flags = PyBUF_C_CONTIGUOUS | PyBUF_FORMAT;
    if (PyObject_GetBuffer(po, &P, flags) < 0)
        return NULL;
    if (PyObject_GetBuffer(dobj, &d, flags | PyBUF_WRITABLE) < 0) {
        PyBuffer_Release(&P);
        return NULL;
    }
    if (PyObject_GetBuffer(tobj, &th, flags | PyBUF_WRITABLE) < 0) {
        PyBuffer_Release(&P);
        PyBuffer_Release(&d);
        return NULL;
    }
    PyObject *ret = NULL;
    if (P.ndim == 3 && P.shape[0] == 5 && P.shape[2] == 3 && strcmp(P.format, "d") == 0
        && d.ndim == 1 && th.ndim == 1 && d.shape[0] == P.shape[1] && th.shape[0] == P.shape[1]
        && strcmp(d.format, "d") == 0 && strcmp(th.format, "d") == 0) {
        Py_ssize_t K = P.shape[1];
        for (Py_ssize_t k = 0; k < K; k++)
            minimize_one(P.buf, K, k, d.buf, th.buf);
        ret = Py_None;
        Py_INCREF(ret);
    } else {
        PyErr_SetString(PyExc_ValueError, "P (5, K, 3), d (K,) and theta (K,) float64 expected");
    }
    PyBuffer_Release(&P);
    PyBuffer_Release(&d);
    PyBuffer_Release(&th);
    return ret;
}

static PyMethodDef methods[] = {
    {"minimize", py_minimize, METH_VARARGS,
     "minimize(P, d, theta): each pair's closest approach along a step's dense output"},
    {"near", py_near, METH_VARARGS, "near(pos, r2, pairs) -> count: the pairs closer than r"},
    {"dense", py_dense, METH_VARARGS,
     "dense(pos, vel, k, out) -> (min |x_ij|^2, pair potential): every pair's force"},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_agent_dense",
                                    "The whole swarm's pair forces, vectorised.", -1, methods};

PyMODINIT_FUNC PyInit__agent_dense(void) { return PyModule_Create(&module); }
