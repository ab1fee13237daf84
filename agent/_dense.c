/* _agent_dense: the whole swarm's pair forces in one pass, vectorised (agent/core/pairwise.py,
 * pair_force_dense, is its documentation and its Python face).
 *
 * dense(pos, vel, k, out, threads=1) -> (min |x_ij|^2, U^R)
 * workers() -> count             the worker threads started in this process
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
 * where the CPU has them, chosen at load time; SSE2 otherwise), a block of pairs in three
 * passes (dense_terms), exp by a degree-13 polynomial after Cody-Waite reduction (relative
 * error below 3e-16 on [-700, 0]); from SPLIT_MIN agents, RANGES row ranges shared by up to
 * `threads` threads, the same bits for any number of them (dense). It is not the bit-exact
 * kernel the agents and the sampled mode share (pairwise.py's three passes): it agrees with
 * it to rounding (tests/test_continuous.py), which is all an adaptive integrator at
 * rtol >= 1e-13 can see.
 */
#define PY_SSIZE_T_CLEAN
#define _GNU_SOURCE
#include <Python.h>
#include <math.h>
#include <pthread.h>
#include <sched.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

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

/* Pairs (i, j) for j in a block of BLOCK: three passes over the block (separations and their
   square roots; the exps; the forces), each a loop of independent iterations that the CPU
   overlaps, where one pass with sqrt, exp and division in a chain per pair stalls on it.
   The block's intermediates stay in L1. */
#define BLOCK 64

/* Rows [r0, r1) of the pair triangle (the pairs (i, j > i) for r0 <= i < r1). s: SoA positions
   (3 rows of np, padded), sv velocities (or NULL), f/low: (3, np). Row i's own sum goes into
   f[i] with low[i], the reactions of this range's earlier rows on i; low[j] for j >= r1 keeps
   the reactions of the range's rows on the later ones. att, ali are constants where dense_rows
   calls it, so each combination is its own loop. */
static inline __attribute__((always_inline)) void dense_terms(
    const int att, const int ali, Py_ssize_t r0, Py_ssize_t r1, Py_ssize_t n, Py_ssize_t np,
    const double *s, const double *sv, const K *k, double *f, double *low, double *min_q,
    double *energy)
{
    const double *x = s, *y = s + np, *z = s + 2 * np;
    const double *vx = sv, *vy = sv ? sv + np : NULL, *vz = sv ? sv + 2 * np : NULL;
    double *lx = low, *ly = low + np, *lz = low + 2 * np;
    double bq[BLOCK] __attribute__((aligned(32))), bd[BLOCK] __attribute__((aligned(32)));
    double br[BLOCK] __attribute__((aligned(32))), ba[BLOCK] __attribute__((aligned(32)));
    double bo[BLOCK] __attribute__((aligned(32)));
    for (int c = 0; c < 3; c++)
        memset(low + c * np + r0, 0, sizeof(double) * (size_t)(np - r0));
    v4 mq = splat(INFINITY), en = splat(0.0);
    for (Py_ssize_t i = r0; i < r1; i++) {
        double xi = x[i], yi = y[i], zi = z[i];
        double ui = ali ? vx[i] : 0.0, wi = ali ? vy[i] : 0.0, ti = ali ? vz[i] : 0.0;
        v4 hx = splat(0.0), hy = splat(0.0), hz = splat(0.0);
        for (Py_ssize_t j0 = (i + 1) & ~(Py_ssize_t)3; j0 < n; j0 += BLOCK) {
            Py_ssize_t m = n - j0 < BLOCK ? ((n - j0 + 3) & ~(Py_ssize_t)3) : BLOCK;
            for (Py_ssize_t b = 0; b < m; b += 4) {
                v4 dx = xi - load(x + j0 + b), dy = yi - load(y + j0 + b);
                v4 dz = zi - load(z + j0 + b);
                v4 q = dx * dx + dy * dy + dz * dz;
                store(bq + b, q);
                store(bd + b, vsqrt(q));
            }
            for (Py_ssize_t b = 0; b < m; b += 4) {
                v4 d = load(bd + b);
                store(br + b, vexp(-d * k->ilr));
                if (att)
                    store(ba + b, vexp(-d * k->ila));
                if (ali)
                    store(bo + b, vexp(-d * k->ilo));
            }
            for (Py_ssize_t b = 0; b < m; b += 4) {
                Py_ssize_t j = j0 + b;
                v4i jj = {j, j + 1, j + 2, j + 3};
                v4i live = (jj > (int64_t)i) & (jj < (int64_t)n);
                v4 dx = xi - load(x + j), dy = yi - load(y + j), dz = zi - load(z + j);
                v4 q = load(bq + b), d = load(bd + b), er = load(br + b);
                v4i on = live & (q > 0.0) & (q <= k->zr2);
                v4 w = k->ar * er;
                v4 u = k->cr * er;
                if (att) {
                    v4 ea = load(ba + b);
                    w -= k->aa * ea;
                    u -= k->ca * ea;
                }
                w = w / d;
                if (ali) {
                    v4 dot = (ui - load(vx + j)) * dx + (wi - load(vy + j)) * dy
                             + (ti - load(vz + j)) * dz;
                    w -= k->co * load(bo + b) * dot / q;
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
        }
        f[i] = lx[i] + ((hx[0] + hx[1]) + (hx[2] + hx[3]));
        f[np + i] = ly[i] + ((hy[0] + hy[1]) + (hy[2] + hy[3]));
        f[2 * np + i] = lz[i] + ((hz[0] + hz[1]) + (hz[2] + hz[3]));
    }
    *min_q = fmin(fmin(mq[0], mq[1]), fmin(mq[2], mq[3]));
    *energy = (en[0] + en[1]) + (en[2] + en[3]);
}

typedef struct {
    Py_ssize_t r0, r1, n, np;
    const double *s, *sv;
    const K *k;
    double *f, *low, min_q, energy;
} Rows;

CLONES
static void dense_rows(Rows *r)
{
    const K *k = r->k;
    if (k->ali && k->att)
        dense_terms(1, 1, r->r0, r->r1, r->n, r->np, r->s, r->sv, k, r->f, r->low, &r->min_q,
                    &r->energy);
    else if (k->ali)
        dense_terms(0, 1, r->r0, r->r1, r->n, r->np, r->s, r->sv, k, r->f, r->low, &r->min_q,
                    &r->energy);
    else if (k->att)
        dense_terms(1, 0, r->r0, r->r1, r->n, r->np, r->s, r->sv, k, r->f, r->low, &r->min_q,
                    &r->energy);
    else
        dense_terms(0, 0, r->r0, r->r1, r->n, r->np, r->s, r->sv, k, r->f, r->low, &r->min_q,
                    &r->energy);
}

/* Swarms of SPLIT_MIN agents or more are cut into RANGES row ranges of equal pair counts, each
   with its own reactions buffer, and a row's force is its range's sum plus the earlier ranges'
   reactions, added in range order: the result depends on N only, not on how many threads ran
   the ranges. The calling thread and up to threads - 1 workers (started on first use, then
   kept) take ranges in turn. */
#define SPLIT_MIN 128
#define RANGES 8
#define SPIN_NS 200000LL /* how long a waiting thread polls before it sleeps [ns]: about one
                            right-hand side of a few hundred agents, so a worker is awake for
                            the next */

typedef struct {
    Rows r[RANGES];
} Job;

static struct {
    pthread_mutex_t mu, user;
    pthread_cond_t go, done;
    Job *job;
    unsigned long state;    /* generation << 4 | the next range to take */
    unsigned long finished; /* ranges of this generation done */
    int workers;            /* started */
    int helpers;            /* workers 0 .. helpers - 1 take part in this generation */
} W = {PTHREAD_MUTEX_INITIALIZER, PTHREAD_MUTEX_INITIALIZER, PTHREAD_COND_INITIALIZER,
       PTHREAD_COND_INITIALIZER, NULL, 0, 0, 0, 0};

static long long now_ns(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (long long)t.tv_sec * 1000000000LL + t.tv_nsec;
}

static void relax(void)
{
#if defined(__x86_64__) || defined(__i386__)
    __builtin_ia32_pause();
#endif
}

/* take and run ranges of generation gen until none is left */
static void take_ranges(unsigned long gen)
{
    for (;;) {
        unsigned long st = __atomic_load_n(&W.state, __ATOMIC_ACQUIRE);
        if (st >> 4 != gen || (st & 15) >= RANGES)
            return;
        if (!__atomic_compare_exchange_n(&W.state, &st, st + 1, 0, __ATOMIC_ACQ_REL,
                                         __ATOMIC_ACQUIRE))
            continue;
        dense_rows(&W.job->r[st & 15]);
        if (__atomic_add_fetch(&W.finished, 1, __ATOMIC_ACQ_REL) == RANGES) {
            pthread_mutex_lock(&W.mu);
            pthread_cond_broadcast(&W.done);
            pthread_mutex_unlock(&W.mu);
        }
    }
}

static void *worker(void *arg)
{
    int id = (int)(intptr_t)arg, took = 0;
    unsigned long seen = 0, gen;
    for (;;) {
        /* polls only after a generation it took part in: one that did not sleeps */
        long long end = took ? now_ns() + SPIN_NS : 0;
        while ((gen = __atomic_load_n(&W.state, __ATOMIC_ACQUIRE) >> 4) == seen
               && now_ns() < end)
            for (int p = 0; p < 64; p++)
                relax();
        if (gen == seen) {
            pthread_mutex_lock(&W.mu);
            while ((gen = __atomic_load_n(&W.state, __ATOMIC_ACQUIRE) >> 4) == seen)
                pthread_cond_wait(&W.go, &W.mu);
            pthread_mutex_unlock(&W.mu);
        }
        seen = gen;
        took = id < __atomic_load_n(&W.helpers, __ATOMIC_ACQUIRE);
        if (took)
            take_ranges(gen); /* which reads the job only for a range of this generation */
    }
    return NULL;
}

/* a forked child has no workers: it starts its own on first use */
static void after_fork_child(void)
{
    pthread_mutex_init(&W.mu, NULL);
    pthread_mutex_init(&W.user, NULL);
    pthread_cond_init(&W.go, NULL);
    pthread_cond_init(&W.done, NULL);
    W.state = W.finished = 0;
    W.workers = 0;
}

/* start workers up to want (called with the GIL held); how many are running */
static int start_workers(int want)
{
    while (W.workers < want) {
        pthread_t t;
        pthread_attr_t attr;
        if (pthread_attr_init(&attr) != 0)
            break;
        pthread_attr_setdetachstate(&attr, PTHREAD_CREATE_DETACHED);
        int ok = pthread_create(&t, &attr, worker, (void *)(intptr_t)W.workers) == 0;
        pthread_attr_destroy(&attr);
        if (!ok)
            break;
        W.workers++;
    }
    return W.workers < want ? W.workers : want;
}

/* every pair's force into f (3, np); low (3 RANGES, np) scratch; helpers workers may help */
static void dense(Py_ssize_t n, Py_ssize_t np, const double *s, const double *sv, const K *k,
                  double *f, double *low, int helpers, double *min_q, double *energy)
{
    Job job;
    Rows one = {0, n, n, np, s, sv, k, f, low, INFINITY, 0.0};
    if (n < SPLIT_MIN) {
        dense_rows(&one);
        *min_q = one.min_q;
        *energy = one.energy;
        return;
    }
    /* range q starts where the rows before it hold q / RANGES of the pairs */
    double total = 0.5 * (double)n * (double)(n - 1), sum = 0.0;
    Py_ssize_t row = 0;
    for (int q = 0; q < RANGES; q++) {
        Py_ssize_t r0 = row;
        while (row < n && (q == RANGES - 1 || sum < total * (q + 1) / RANGES))
            sum += (double)(n - 1 - row++);
        job.r[q] = one;
        job.r[q].r0 = r0;
        job.r[q].r1 = row;
        job.r[q].low = low + 3 * np * q;
    }
    if (helpers > 0) {
        pthread_mutex_lock(&W.mu);
        unsigned long gen = (W.state >> 4) + 1;
        W.job = &job;
        W.finished = 0;
        __atomic_store_n(&W.helpers, helpers, __ATOMIC_RELEASE);
        __atomic_store_n(&W.state, gen << 4, __ATOMIC_RELEASE);
        pthread_cond_broadcast(&W.go);
        pthread_mutex_unlock(&W.mu);
        take_ranges(gen);
        long long end = now_ns() + SPIN_NS;
        while (__atomic_load_n(&W.finished, __ATOMIC_ACQUIRE) < RANGES && now_ns() < end)
            for (int p = 0; p < 64; p++)
                relax();
        pthread_mutex_lock(&W.mu);
        while (__atomic_load_n(&W.finished, __ATOMIC_ACQUIRE) < RANGES)
            pthread_cond_wait(&W.done, &W.mu);
        pthread_mutex_unlock(&W.mu);
    } else {
        for (int q = 0; q < RANGES; q++)
            dense_rows(&job.r[q]);
    }
    /* each later range's rows: the earlier ranges' reactions on them, in range order */
    double mq = INFINITY, en = 0.0;
    for (int q = 0; q < RANGES; q++) {
        for (int e = 0; e < q; e++)
            for (int c = 0; c < 3; c++) {
                const double *l = job.r[e].low + c * np;
                for (Py_ssize_t i = job.r[q].r0; i < job.r[q].r1; i++)
                    f[c * np + i] += l[i];
            }
        mq = fmin(mq, job.r[q].min_q);
        en += job.r[q].energy;
    }
    *min_q = mq;
    *energy = en;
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
    int threads = 1;
    if (!PyArg_ParseTuple(args, "OOOO|i", &po, &vo, &ko, &oo, &threads))
        return NULL;
    if (threads < 1) {
        PyErr_Format(PyExc_ValueError, "threads must be >= 1, got %d", threads);
        return NULL;
    }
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
    double *buf = malloc(sizeof(double) * (size_t)((9 + 3 * RANGES) * np + 4));
    double min_q = INFINITY, energy = 0.0;
    if (buf != NULL) {
        double *s = buf, *sv = buf + 3 * np, *f = buf + 6 * np, *low = buf + 9 * np;
        to_soa(pos.buf, n, np, s);
        if (has_vel)
            to_soa(vel.buf, n, np, sv);
        int helpers = n >= SPLIT_MIN ? start_workers((threads < RANGES ? threads : RANGES) - 1)
                                     : 0;
        Py_BEGIN_ALLOW_THREADS
        /* one caller at a time has the workers; another runs every range itself */
        if (helpers > 0 && pthread_mutex_trylock(&W.user) != 0)
            helpers = 0;
        dense(n, np, s, k.ali ? sv : NULL, &k, f, low, helpers, &min_q, &energy);
        if (helpers > 0)
            pthread_mutex_unlock(&W.user);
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

static PyObject *py_workers(PyObject *self, PyObject *args)
{
    return PyLong_FromLong(W.workers);
}

static PyMethodDef methods[] = {
    {"workers", py_workers, METH_NOARGS, "workers() -> the pair pass's worker threads running"},
    {"minimize", py_minimize, METH_VARARGS,
     "minimize(P, d, theta): each pair's closest approach along a step's dense output"},
    {"near", py_near, METH_VARARGS, "near(pos, r2, pairs) -> count: the pairs closer than r"},
    {"dense", py_dense, METH_VARARGS,
     "dense(pos, vel, k, out, threads=1) -> (min |x_ij|^2, pair potential): every pair's "
     "force"},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_agent_dense",
                                    "The whole swarm's pair forces, vectorised.", -1, methods};

PyMODINIT_FUNC PyInit__agent_dense(void)
{
    if (pthread_atfork(NULL, NULL, after_fork_child) != 0) {
        PyErr_SetString(PyExc_OSError, "pthread_atfork failed");
        return NULL;
    }
    return PyModule_Create(&module);
}
