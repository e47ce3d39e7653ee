/*
 * Copyright 2026 damper_ros maintainers
 *
 * Licensed under the Apache License, Version 2.0 (the "License");
 * you may not use this file except in compliance with the License.
 * You may obtain a copy of the License at
 *
 *     http://www.apache.org/licenses/LICENSE-2.0
 *
 * Unless required by applicable law or agreed to in writing, software
 * distributed under the License is distributed on an "AS IS" BASIS,
 * WITHOUT WARRANTIES OR CONDITIONS OF ANY KIND, either express or implied.
 * See the License for the specific language governing permissions and
 * limitations under the License.
 */

/*
 * damper_ros.core._batch: BatchDamper.run compiled, N dampers stepped over many steps in one
 * call.  The formulas are _formulas.h's, shared with _kernel.c and twin to reference.py:
 * Theorem 1 of (3.4) cancellation-free, the ledger (3.5), the projection
 * (4.1) on the whole gap domain, F_d (2.9)-(2.12) with direction-dependent exits (Watanabe
 * & Yoshikawa 2024).  Units: m, m/s, N, J, s.
 *
 * Layout: structure of arrays.  `coef` is (NCOEF, N), `state` (NSTATE, N), `counts`
 * (NCOUNT, N), all C-contiguous; the row numbers are the enums below and the tuples
 * COEF_ROWS, STATE_ROWS, COUNT_ROWS of batch.py.  The dampers are taken in blocks of BLOCK,
 * each block stepped through all steps, so its state stays in the first-level cache; the
 * inner loops run over the dampers of a block, without branches, and the compiler turns them
 * into vector instructions (sqrt, division and selects included: built with -O3 -fno-math-errno
 * -fno-trapping-math; no value of the model traps, and the results are the same doubles).
 * log1p, which has no vector form in the C library, runs in a loop of its own.
 *
 * Each damper's numbers are the scalar kernel's (the same formulas, no fused multiply-adds:
 * -ffp-contract=off); the numpy path of batch.py differs by rounding only (its in-place
 * forms); test/test_batch.py checks both to 1e-12.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdint.h>
#include <string.h>

#include "_formulas.h"

enum {  /* rows of coef: a sub-piston's rows from SUB_U (upper) or SUB_L (lower) */
    K = 0, TWO_M_DT, A, A2C, C4, LO, HI, CS, CTS, NSUB
};
enum {  /* a channel's rows from CH_U or CH_L */
    T0 = 0, SLOPE, TMAX, G, C1, C2, NCH, EPOS, ENEG, NCHAN
};
enum {
    SUB_U = 0, SUB_L = NSUB, CH_U = 2 * NSUB, CH_L = 2 * NSUB + NCHAN,
    S_LOCK = 2 * NSUB + 2 * NCHAN, A2, K_DYN, NCOEF
};
enum {  /* rows of state */
    UU = 0, VU, DU, WU, PU, UL, VL, DL, WL, PL, UM, ED, NSTATE
};
enum {  /* rows of counts */
    N_ULO = 0, N_UHI, N_LLO, N_LHI, N_LOCK, NCOUNT
};

#define BLOCK 256

#if defined(__GNUC__) && !defined(__clang__) && defined(__x86_64__)
#define CLONES __attribute__((target_clones("avx512f", "avx2", "default")))
#else
#define CLONES
#endif

typedef struct {
    const double *c;   /* coef rows, stride N */
    double *s;         /* state rows, stride N */
    int64_t *n;        /* count rows, stride N */
    Py_ssize_t N;
} Batch;

#define ROW(p, r, N) ((p) + (Py_ssize_t)(r) * (N))

/* (3.4) by Theorem 1, ledger (3.5), projection (4.1): one sub-piston of dampers [j0, j1) */
static inline void sub_loop(const double *restrict Kc, const double *restrict tM, const double *restrict a,
                            const double *restrict a2, const double *restrict c4, const double *restrict C,
                            const double *restrict Ct, const double *restrict lo, const double *restrict hi,
                            double *restrict U, double *restrict V, double *restrict D,
                            double *restrict W, double *restrict P, int64_t *restrict n_lo,
                            int64_t *restrict n_hi, const double *restrict uh,
                            const double *restrict ue, double dt, Py_ssize_t n)
{
    for (Py_ssize_t j = 0; j < n; j++) {
        const double f = Kc[j] * uh[j];                              /* f_{n+1/2} = K u_m, N */
        const double Vb = theorem1_vbar(Kc[j], tM[j], a[j], a2[j], c4[j], U[j], V[j], f);
        V[j] = 2.0 * Vb - V[j];
        const double U1 = U[j] + Vb * dt;                            /* m */
        D[j] += ledger_dissipation(C[j], Ct[j], Vb, dt);
        W[j] += ledger_work(Vb, f, dt);
        int below, above;
        const double Up = project_gap(U1, ue[j], lo[j], hi[j], &below, &above);
        P[j] += projection_energy(Kc[j], Up, U1);                    /* 0 unless projected */
        U[j] = Up;
        n_lo[j] += below;
        n_hi[j] += above;
    }
}

static inline void sub_block(const Batch *b, int side, int srow, int nlo, int nhi, const double *uh,
                             const double *ue, double dt, Py_ssize_t j0, Py_ssize_t j1)
{
    const Py_ssize_t N = b->N;
#define C_(r) (ROW(b->c, side + (r), N) + j0)
#define S_(r) (ROW(b->s, srow + (r), N) + j0)
    sub_loop(C_(K), C_(TWO_M_DT), C_(A), C_(A2C), C_(C4), C_(CS), C_(CTS), C_(LO), C_(HI), S_(0), S_(1),
             S_(2), S_(3), S_(4), ROW(b->n, nlo, N) + j0, ROW(b->n, nhi, N) + j0, uh + j0, ue + j0, dt,
             j1 - j0);
#undef C_
#undef S_
}

/* the gap (2.12), clamped, and the argument of (2.5)'s log1p for one channel */
static inline void gap_block(const Batch *b, int ch, int srow, double *restrict t, double *restrict x,
                             Py_ssize_t j0, Py_ssize_t j1)
{
    const Py_ssize_t N = b->N;
    const double *restrict t0 = ROW(b->c, ch + T0, N), *restrict s = ROW(b->c, ch + SLOPE, N);
    const double *restrict tm = ROW(b->c, ch + TMAX, N), *restrict c1 = ROW(b->c, ch + C1, N);
    const double *restrict c2 = ROW(b->c, ch + C2, N);
    const double *restrict U = ROW(b->s, srow, N), *restrict um = ROW(b->s, UM, N);
    for (Py_ssize_t j = j0; j < j1; j++) {
        const double y = channel_gap(t0[j], s[j], tm[j], U[j] - um[j]);  /* (2.12), m */
        t[j - j0] = y;
        x[j - j0] = channel_log_arg(c1[j], c2[j], y);
    }
}

/* F_d (2.9)-(2.11) of dampers [j0, j1) at velocities v; locks counted */
static inline void force_block(const Batch *b, const double *restrict v, double *restrict F,
                               Py_ssize_t j0, Py_ssize_t j1)
{
    const Py_ssize_t N = b->N, n = j1 - j0;
    double tu[BLOCK], xu[BLOCK], tl[BLOCK], xl[BLOCK];
    gap_block(b, CH_U, UU, tu, xu, j0, j1);
    gap_block(b, CH_L, UL, tl, xl, j0, j1);
    for (Py_ssize_t i = 0; i < n; i++) {  /* no vector log1p in libm: a scalar loop of its own */
        xu[i] = log1p(xu[i]);
        xl[i] = log1p(xl[i]);
    }
    const double *restrict gu = ROW(b->c, CH_U + G, N), *restrict gl = ROW(b->c, CH_L + G, N);
    const double *restrict nu = ROW(b->c, CH_U + NCH, N), *restrict nl = ROW(b->c, CH_L + NCH, N);
    const double *restrict eup = ROW(b->c, CH_U + EPOS, N), *restrict eun = ROW(b->c, CH_U + ENEG, N);
    const double *restrict elp = ROW(b->c, CH_L + EPOS, N), *restrict eln = ROW(b->c, CH_L + ENEG, N);
    const double *restrict Sl = ROW(b->c, S_LOCK, N), *restrict A2c = ROW(b->c, A2, N);
    const double *restrict kd = ROW(b->c, K_DYN, N);
    const double *restrict Cu = ROW(b->c, SUB_U + CS, N), *restrict Ctu = ROW(b->c, SUB_U + CTS, N);
    const double *restrict Cl = ROW(b->c, SUB_L + CS, N), *restrict Ctl = ROW(b->c, SUB_L + CTS, N);
    const double *restrict Vu = ROW(b->s, VU, N), *restrict Vl = ROW(b->s, VL, N);
    int64_t *restrict lock = ROW(b->n, N_LOCK, N);
    for (Py_ssize_t i = 0; i < n; i++) {
        const Py_ssize_t j = j0 + i;
        const double gu_ = gu[j] / xu[i], gl_ = gl[j] / xl[i];       /* phi / t^3, 1/(Pa s) */
        const double phu = gu_ * tu[i] * tu[i] * tu[i];              /* (2.5), m^3/(Pa s) */
        const double phl = gl_ * tl[i] * tl[i] * tl[i];
        const double S0 = nu[j] * phu + nl[j] * phl;                 /* (2.10) */
        const int64_t locked = S0 <= Sl[j];
        lock[j] += locked;
        const double S = locked ? Sl[j] : S0;                        /* C_m held at C_m_max */
        const int64_t pos = v[i] >= 0.0;                             /* exits: low ends if V_m >= 0 */
        const double qu = exit_ratio(gu_, tu[i], pos ? eup[j] : eun[j]);
        const double ql = exit_ratio(gl_, tl[i], pos ? elp[j] : eln[j]);
        const double Ct_m = main_ct(kd[j], nu[j], qu, phu, nl[j], ql, phl, S);  /* (2.11) */
        F[i] = damper_force_of(A2c[j] / S, Ct_m, v[i], Cu[j], Ctu[j], Vu[j], Cl[j], Ctl[j], Vl[j]);
    }
}

/* all steps for dampers [j0, j1); F_d into F rows every `every` steps, the F_d v ledger if asked */
CLONES static void run_block(const Batch *b, const double *uh, const double *ue, const double *v,
                             double *F, double *E, Py_ssize_t steps, Py_ssize_t every, int ledger,
                             double dt, Py_ssize_t j0, Py_ssize_t j1)
{
    const Py_ssize_t N = b->N, n = j1 - j0;
    double Fb[BLOCK];
    double *restrict um = ROW(b->s, UM, N), *restrict Ed = ROW(b->s, ED, N);
    for (Py_ssize_t k = 0; k < steps; k++) {
        const double *uhk = uh + k * N, *uek = ue + k * N, *vk = v + k * N;
        sub_block(b, SUB_U, UU, N_ULO, N_UHI, uhk, uek, dt, j0, j1);
        sub_block(b, SUB_L, UL, N_LLO, N_LHI, uhk, uek, dt, j0, j1);
        memcpy(um + j0, uek + j0, (size_t)n * sizeof(double));
        const int out = (k + 1) % every == 0;
        if (ledger || out) {
            force_block(b, vk + j0, Fb, j0, j1);
            if (ledger)
                for (Py_ssize_t i = 0; i < n; i++)
                    Ed[j0 + i] += Fb[i] * vk[j0 + i] * dt;           /* work of F_d, J */
            if (out) {
                const Py_ssize_t r = (k + 1) / every - 1;
                memcpy(F + r * N + j0, Fb, (size_t)n * sizeof(double));
                if (E)
                    memcpy(E + r * N + j0, Ed + j0, (size_t)n * sizeof(double));
            }
        }
    }
}

static int get(PyObject *o, Py_buffer *view, int writable, const char *fmt, Py_ssize_t rows,
               Py_ssize_t N, const char *what)
{
    if (PyObject_GetBuffer(o, view, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | (writable ? PyBUF_WRITABLE : 0)) < 0)
        return -1;
    const int ok_fmt = strcmp(view->format, fmt) == 0 ||
                       (fmt[0] == 'q' && strcmp(view->format, "l") == 0 && sizeof(long) == 8);
    if (!ok_fmt || view->len != rows * N * view->itemsize) {
        PyErr_Format(PyExc_ValueError, "%s: a C-contiguous (%zd, %zd) array of '%s' expected", what, rows,
                     N, fmt);
        PyBuffer_Release(view);
        view->obj = NULL;
        return -1;
    }
    return 0;
}

/* run(coef, state, counts, u_half, u_end, v, F, E | None, steps, every, ledger, dt) */
static PyObject *run(PyObject *self, PyObject *args)
{
    PyObject *o[8];
    Py_ssize_t steps, every;
    int ledger;
    double dt;
    Py_buffer bv[8];
    memset(bv, 0, sizeof(bv));
    (void)self;
    if (!PyArg_ParseTuple(args, "OOOOOOOOnnpd", &o[0], &o[1], &o[2], &o[3], &o[4], &o[5], &o[6], &o[7],
                          &steps, &every, &ledger, &dt))
        return NULL;
    if (steps < 0 || every < 1) {
        PyErr_SetString(PyExc_ValueError, "run: steps >= 0 and every >= 1 expected");
        return NULL;
    }
    if (PyObject_GetBuffer(o[1], &bv[1], PyBUF_ND) < 0)
        return NULL;
    const Py_ssize_t N = bv[1].ndim == 2 ? bv[1].shape[1] : 0;
    PyBuffer_Release(&bv[1]);
    memset(&bv[1], 0, sizeof(bv[1]));
    const Py_ssize_t n_out = steps / every;
    PyObject *ret = NULL;
    if (get(o[0], &bv[0], 0, "d", NCOEF, N, "coef") || get(o[1], &bv[1], 1, "d", NSTATE, N, "state") ||
        get(o[2], &bv[2], 1, "q", NCOUNT, N, "counts") || get(o[3], &bv[3], 0, "d", steps, N, "u_half") ||
        get(o[4], &bv[4], 0, "d", steps, N, "u_end") || get(o[5], &bv[5], 0, "d", steps, N, "v") ||
        get(o[6], &bv[6], 1, "d", n_out, N, "F"))
        goto done;
    if (o[7] != Py_None && get(o[7], &bv[7], 1, "d", n_out, N, "E"))
        goto done;
    Batch b = {bv[0].buf, bv[1].buf, bv[2].buf, N};
    Py_BEGIN_ALLOW_THREADS
    for (Py_ssize_t j0 = 0; j0 < N; j0 += BLOCK) {
        const Py_ssize_t j1 = j0 + BLOCK < N ? j0 + BLOCK : N;
        run_block(&b, bv[3].buf, bv[4].buf, bv[5].buf, bv[6].buf, o[7] != Py_None ? bv[7].buf : NULL,
                  steps, every, ledger, dt, j0, j1);
    }
    Py_END_ALLOW_THREADS
    ret = Py_None;
    Py_INCREF(ret);
done:
    for (int i = 0; i < 8; i++)
        if (bv[i].obj)
            PyBuffer_Release(&bv[i]);
    return ret;
}

/* line(ts, us, t_ns, dt_ns, half, end): u_m of N dampers at t + (j + 1/2) dt and t + (j + 1) dt
 * (j < n, the rows of half and end, (n, N) C-contiguous float64) on the line through the knots ts (a
 * list of int ns) and us (a list of as many tuples of N floats); bank.py's BankInput.half_end.  The
 * walk and the arithmetic are _kernel.c's half_end, column by column: times doubled, as integers
 * relative to 2 t, so every query time is exact; the fraction within a segment is one division. */
static PyObject *line(PyObject *self, PyObject *args)
{
    PyObject *ts, *us, *oh, *oe;
    long long t_ns, dt_ns;
    (void)self;
    if (!PyArg_ParseTuple(args, "O!O!LLOO", &PyList_Type, &ts, &PyList_Type, &us, &t_ns, &dt_ns, &oh, &oe))
        return NULL;
    const Py_ssize_t len = PyList_GET_SIZE(ts);
    if (len == 0 || PyList_GET_SIZE(us) != len) {
        PyErr_SetString(PyExc_ValueError, "line: knots and values of one non-zero length expected");
        return NULL;
    }
    Py_buffer bh, be;
    memset(&bh, 0, sizeof(bh));
    memset(&be, 0, sizeof(be));
    if (PyObject_GetBuffer(oh, &bh, PyBUF_ND | PyBUF_WRITABLE | PyBUF_C_CONTIGUOUS) < 0)
        return NULL;
    PyObject *ret = NULL;
    if (PyObject_GetBuffer(oe, &be, PyBUF_ND | PyBUF_WRITABLE | PyBUF_C_CONTIGUOUS) < 0)
        goto done;
    if (bh.ndim != 2 || be.ndim != 2 || bh.shape[0] != be.shape[0] || bh.shape[1] != be.shape[1] ||
        bh.itemsize != 8 || be.itemsize != 8) {
        PyErr_SetString(PyExc_ValueError, "line: two float64 arrays of one shape (n, N) expected");
        goto done;
    }
    const Py_ssize_t n = bh.shape[0], N = bh.shape[1];
    for (Py_ssize_t k = 0; k < len; k++) {
        PyObject *row = PyList_GET_ITEM(us, k);
        if (!PyTuple_Check(row) || PyTuple_GET_SIZE(row) != N) {
            PyErr_SetString(PyExc_ValueError, "line: each knot's values: a tuple of N floats expected");
            goto done;
        }
        for (Py_ssize_t i = 0; i < N; i++)
            if (!PyFloat_CheckExact(PyTuple_GET_ITEM(row, i))) {
                PyErr_SetString(PyExc_ValueError, "line: each knot's values: a tuple of N floats expected");
                goto done;
            }
    }
#define T2(k) (2 * PyLong_AsLongLong(PyList_GET_ITEM(ts, (k))) - 2 * t_ns)
#define U(row, i) PyFloat_AS_DOUBLE(PyTuple_GET_ITEM((row), (i)))
    const Py_ssize_t top = len - 1;
    const long long last2 = T2(top);
    PyObject *const last_u = PyList_GET_ITEM(us, top);
    Py_ssize_t k = top;
    while (k > 0 && T2(k - 1) >= dt_ns)
        k -= 1;
    long long ta2 = k > 0 ? T2(k - 1) : 0, tb2 = T2(k);
    PyObject *ua = k > 0 ? PyList_GET_ITEM(us, k - 1) : NULL, *ub = PyList_GET_ITEM(us, k);
    double *half = bh.buf, *end = be.buf;
    for (Py_ssize_t j = 1; j <= 2 * n; j++) {
        const long long q = j * dt_ns; /* doubled query time, ns, relative */
        double *out = ((j & 1) ? half : end) + ((j - 1) / 2) * N;
        if (q >= last2) {
            for (Py_ssize_t i = 0; i < N; i++)
                out[i] = U(last_u, i);
            continue;
        }
        while (k < top && tb2 < q) {
            k += 1;
            ta2 = tb2;
            ua = ub;
            tb2 = T2(k);
            ub = PyList_GET_ITEM(us, k);
        }
        if (k == 0) {
            for (Py_ssize_t i = 0; i < N; i++)
                out[i] = U(ub, i);
            continue;
        }
        const double frac = (double)(q - ta2) / (double)(tb2 - ta2);
        for (Py_ssize_t i = 0; i < N; i++) {
            const double a = U(ua, i);
            out[i] = a + (U(ub, i) - a) * frac;
        }
    }
#undef T2
#undef U
    if (!PyErr_Occurred()) {
        ret = Py_None;
        Py_INCREF(ret);
    }
done:
    PyBuffer_Release(&bh);
    if (be.obj)
        PyBuffer_Release(&be);
    return ret;
}

/* energies(state, factors, out): E of (3.5) for N dampers, out (2, N) = M/2 V^2 + K/2 U^2 per
 * sub-piston; factors (4, N) are M_u/2, M_l/2, K_u/2, K_l/2 (bank.py's DamperBank.energies). */
static PyObject *energies(PyObject *self, PyObject *args)
{
    PyObject *o[3];
    Py_buffer bv[3];
    memset(bv, 0, sizeof(bv));
    (void)self;
    if (!PyArg_ParseTuple(args, "OOO", &o[0], &o[1], &o[2]))
        return NULL;
    if (PyObject_GetBuffer(o[0], &bv[0], PyBUF_ND) < 0)
        return NULL;
    const Py_ssize_t N = bv[0].ndim == 2 ? bv[0].shape[1] : 0;
    PyBuffer_Release(&bv[0]);
    memset(&bv[0], 0, sizeof(bv[0]));
    PyObject *ret = NULL;
    if (get(o[0], &bv[0], 0, "d", NSTATE, N, "state") || get(o[1], &bv[1], 0, "d", 4, N, "factors") ||
        get(o[2], &bv[2], 1, "d", 2, N, "out"))
        goto done;
    const double *st = bv[0].buf, *f = bv[1].buf;
    double *out = bv[2].buf;
    for (Py_ssize_t i = 0; i < N; i++) {
        const double Vu = st[VU * N + i], Vl = st[VL * N + i], Uu = st[UU * N + i], Ul = st[UL * N + i];
        out[i] = f[i] * Vu * Vu + f[2 * N + i] * Uu * Uu;
        out[N + i] = f[N + i] * Vl * Vl + f[3 * N + i] * Ul * Ul;
    }
    ret = Py_None;
    Py_INCREF(ret);
done:
    for (int i = 0; i < 3; i++)
        if (bv[i].obj)
            PyBuffer_Release(&bv[i]);
    return ret;
}

static PyMethodDef methods[] = {
    {"run", run, METH_VARARGS, "BatchDamper.run compiled: all steps of all dampers in one call."},
    {"line", line, METH_VARARGS, "BankInput.half_end compiled: N input lines at the step times."},
    {"energies", energies, METH_VARARGS, "DamperBank.energies compiled: E of (3.5) of N dampers."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "damper_ros.core._batch",
                                    "The batch stepper's loop, compiled (batch.py's formulas).", -1, methods,
                                    NULL, NULL, NULL, NULL};

PyMODINIT_FUNC PyInit__batch(void)
{
    PyObject *m = PyModule_Create(&module);
    if (m && (PyModule_AddIntConstant(m, "NCOEF", NCOEF) || PyModule_AddIntConstant(m, "NSTATE", NSTATE) ||
              PyModule_AddIntConstant(m, "NCOUNT", NCOUNT))) {
        Py_DECREF(m);
        return NULL;
    }
    return m;
}
