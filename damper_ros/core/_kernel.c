/*
 * damper_ros.core._kernel: the stepping loop of Damper.advance, the main-piston coefficients and
 * the input line's half- and end-step values, compiled.  The same operations in the same order
 * as the Python reference (damper_ros/model.py: _loop_py, _main_coefficients_py,
 * _half_end_py), so the results
 * are the same doubles: IEEE double arithmetic, no contraction into fused multiply-adds
 * (built with -ffp-contract=off), sqrt and log1p from the C library as Python's math uses.
 * test/test_kernel.py checks the two against each other.
 *
 * Equations: Theorem 1 of (3.4) in the cancellation-free form, the ledger (3.5), the
 * projection (4.1) on the whole gap domain, F_d (2.9)-(2.12) with direction-dependent exits
 * (Watanabe & Yoshikawa 2024).  Units as in model.py: m, m/s, N, J, s.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>

#define PROJ_NONE 0L

static int unpack(PyObject *tuple, Py_ssize_t n, double *out, const char *what)
{
    if (!PyTuple_Check(tuple) || PyTuple_GET_SIZE(tuple) != n) {
        PyErr_Format(PyExc_TypeError, "%s: a tuple of %zd numbers expected", what, n);
        return -1;
    }
    for (Py_ssize_t i = 0; i < n; i++) {
        out[i] = PyFloat_AsDouble(PyTuple_GET_ITEM(tuple, i));
        if (out[i] == -1.0 && PyErr_Occurred())
            return -1;
    }
    return 0;
}

/* loop(kern_u, kern_l, kern_main | None, dt, state, u_half, u_end, v_end | None, forces | None) */
static PyObject *loop(PyObject *self, PyObject *args)
{
    PyObject *kern_u, *kern_l, *kern_main, *state, *uh_in, *ue_in, *v_in, *forces;
    double dt;
    double ku[11], kl[11], km[21], st[12];
    (void)self;
    if (!PyArg_ParseTuple(args, "O!O!OdO!OOOO", &PyTuple_Type, &kern_u, &PyTuple_Type, &kern_l, &kern_main,
                          &dt, &PyTuple_Type, &state, &uh_in, &ue_in, &v_in, &forces))
        return NULL;
    const int with_force = kern_main != Py_None;
    if (unpack(kern_u, 11, ku, "kern_u") || unpack(kern_l, 11, kl, "kern_l") ||
        (with_force && unpack(kern_main, 21, km, "kern_main")))
        return NULL;
    if (!PyTuple_Check(state) || PyTuple_GET_SIZE(state) != 12) {
        PyErr_SetString(PyExc_TypeError, "state: a tuple of 12 items expected");
        return NULL;
    }
    for (Py_ssize_t i = 0; i < 12; i++) {
        if (i == 10)
            continue; /* n, an integer */
        st[i] = PyFloat_AsDouble(PyTuple_GET_ITEM(state, i));
        if (st[i] == -1.0 && PyErr_Occurred())
            return NULL;
    }
    long long n = PyLong_AsLongLong(PyTuple_GET_ITEM(state, 10));
    if (n == -1 && PyErr_Occurred())
        return NULL;
    if (with_force && !PyList_Check(forces)) {
        PyErr_SetString(PyExc_TypeError, "forces: a list expected");
        return NULL;
    }
    /* the clamp codes are small integers: exact as doubles */
    const double Ku = ku[0], tMu = ku[1], au = ku[2], a2u = ku[3], c4u = ku[4], Cu = ku[5], Ctu = ku[6],
                 lou = ku[7], hiu = ku[8];
    const long clu = (long)ku[9], chu = (long)ku[10];
    const double Kl = kl[0], tMl = kl[1], al = kl[2], a2l = kl[3], c4l = kl[4], Cl = kl[5], Ctl = kl[6],
                 lol = kl[7], hil = kl[8];
    const long cll = (long)kl[9], chl = (long)kl[10];
    const double hKu = 0.5 * Ku, hKl = 0.5 * Kl;
    double Uu = st[0], Vu = st[1], Ul = st[2], Vl = st[3], Du = st[4], Wu = st[5], Pu = st[6], Dl = st[7],
           Wl = st[8], Pl = st[9], ue = st[11];
    long n_ulo = 0, n_uhi = 0, n_llo = 0, n_lhi = 0, n_lock = 0, pu = PROJ_NONE, pl = PROJ_NONE;

    PyObject *uh_f = PySequence_Fast(uh_in, "u_half: a sequence expected");
    PyObject *ue_f = uh_f ? PySequence_Fast(ue_in, "u_end: a sequence expected") : NULL;
    PyObject *v_f = (ue_f && with_force) ? PySequence_Fast(v_in, "v_end: a sequence expected") : NULL;
    if (!uh_f || !ue_f || (with_force && !v_f))
        goto fail;
    Py_ssize_t steps = PySequence_Fast_GET_SIZE(uh_f);
    if (PySequence_Fast_GET_SIZE(ue_f) < steps)
        steps = PySequence_Fast_GET_SIZE(ue_f);
    if (with_force && PySequence_Fast_GET_SIZE(v_f) < steps)
        steps = PySequence_Fast_GET_SIZE(v_f);
    PyObject **uh_items = PySequence_Fast_ITEMS(uh_f), **ue_items = PySequence_Fast_ITEMS(ue_f);
    PyObject **v_items = with_force ? PySequence_Fast_ITEMS(v_f) : NULL;

    for (Py_ssize_t i = 0; i < steps; i++) {
        const double uh = PyFloat_AsDouble(uh_items[i]);
        ue = PyFloat_AsDouble(ue_items[i]);
        const double v = with_force ? PyFloat_AsDouble(v_items[i]) : 0.0;
        if (PyErr_Occurred())
            goto fail;
        n += 1;
        /* upper sub-piston: (3.4) by Theorem 1, cancellation-free root */
        double f = Ku * uh;                                  /* N */
        double b = Ku * Uu - tMu * Vu - f;                   /* N */
        double Vb = -2.0 * b / (au + sqrt(a2u + c4u * fabs(b))); /* m/s, (V_n + V_{n+1})/2 */
        double U1 = Uu + Vb * dt;
        Vu = 2.0 * Vb - Vu;
        Du += (Cu + Ctu * fabs(Vb)) * Vb * Vb * dt;          /* (3.5), J */
        Wu += Vb * f * dt;                                   /* (3.5), J */
        double rel = U1 - ue;
        if (rel < lou) {                                     /* (4.1) on the whole gap domain */
            Uu = ue + lou;
            Pu += hKu * (Uu * Uu - U1 * U1);                 /* J, energy added by the projection */
            pu = clu;
            n_ulo += 1;
        } else if (rel > hiu) {
            Uu = ue + hiu;
            Pu += hKu * (Uu * Uu - U1 * U1);
            pu = chu;
            n_uhi += 1;
        } else {
            Uu = U1;
            pu = PROJ_NONE;
        }
        /* lower sub-piston: the same */
        f = Kl * uh;
        b = Kl * Ul - tMl * Vl - f;
        Vb = -2.0 * b / (al + sqrt(a2l + c4l * fabs(b)));
        U1 = Ul + Vb * dt;
        Vl = 2.0 * Vb - Vl;
        Dl += (Cl + Ctl * fabs(Vb)) * Vb * Vb * dt;
        Wl += Vb * f * dt;
        rel = U1 - ue;
        if (rel < lol) {
            Ul = ue + lol;
            Pl += hKl * (Ul * Ul - U1 * U1);
            pl = cll;
            n_llo += 1;
        } else if (rel > hil) {
            Ul = ue + hil;
            Pl += hKl * (Ul * Ul - U1 * U1);
            pl = chl;
            n_lhi += 1;
        } else {
            Ul = U1;
            pl = PROJ_NONE;
        }
        if (with_force) {
            /* F_d (2.9) at the end of the step: gaps (2.12), phi (2.5), C_m and C~_m (2.10)-(2.11) */
            const double t0u = km[0], su = km[1], tmu = km[2], gu_ = km[3], c1u = km[4], c2u = km[5],
                         nu = km[6], eu_pos = km[7], eu_neg = km[8];
            const double t0l = km[9], sl = km[10], tml = km[11], gl_ = km[12], c1l = km[13], c2l = km[14],
                         nl = km[15], el_pos = km[16], el_neg = km[17];
            const double S_lock = km[18], A2 = km[19], k_dyn = km[20];
            double tu = t0u + su * (Uu - ue);
            tu = tu < 0.0 ? 0.0 : (tu > tmu ? tmu : tu);     /* rounding only */
            double tl = t0l + sl * (Ul - ue);
            tl = tl < 0.0 ? 0.0 : (tl > tml ? tml : tl);
            const double gu = gu_ / log1p(c1u / (c2u - tu)); /* phi_u / t_u^3 */
            const double gl = gl_ / log1p(c1l / (c2l - tl));
            const double ph_u = gu * tu * tu * tu;            /* m^3/(Pa s) */
            const double ph_l = gl * tl * tl * tl;
            double S = nu * ph_u + nl * ph_l;
            if (S <= S_lock) {                               /* hydraulic lock: C_m held at C_m_max */
                S = S_lock;
                n_lock += 1;
            }
            double qu, ql;
            if (v >= 0.0) {                                  /* exits at the low ends; pi is in k_dyn */
                qu = gu * tu * tu / (eu_pos - tu);
                ql = gl * tl * tl / (el_pos - tl);
            } else {                                         /* exits at the high ends */
                qu = gu * tu * tu / (eu_neg - tu);
                ql = gl * tl * tl / (el_neg - tl);
            }
            const double Ct_m = k_dyn * (nu * qu * qu * ph_u + nl * ql * ql * ph_l) / (S * S * S);
            const double F = (A2 / S + Ct_m * fabs(v)) * v + (Cu + Ctu * fabs(Vu)) * Vu
                             + (Cl + Ctl * fabs(Vl)) * Vl;   /* (2.9), N */
            PyObject *Fo = PyFloat_FromDouble(F);
            if (!Fo || PyList_Append(forces, Fo) < 0) {
                Py_XDECREF(Fo);
                goto fail;
            }
            Py_DECREF(Fo);
        }
    }
    Py_DECREF(uh_f);
    Py_DECREF(ue_f);
    Py_XDECREF(v_f);
    return Py_BuildValue("(ddddddddddLdlllllll)", Uu, Vu, Ul, Vl, Du, Wu, Pu, Dl, Wl, Pl, n, ue, pu, pl, n_ulo,
                         n_uhi, n_llo, n_lhi, n_lock);
fail:
    Py_XDECREF(uh_f);
    Py_XDECREF(ue_f);
    Py_XDECREF(v_f);
    return NULL;
}

/* half_end(ts, us, t_ns, dt_ns, n): u_m at t + (j + 1/2) dt and t + (j + 1) dt, j < n, as two lists.
 * Times doubled, as integers, so every query time is exact; see PiecewiseLinearInput.half_end. */
static PyObject *half_end(PyObject *self, PyObject *args)
{
    PyObject *ts, *us;
    long long t_ns, dt_ns;
    Py_ssize_t n;
    (void)self;
    if (!PyArg_ParseTuple(args, "O!O!LLn", &PyList_Type, &ts, &PyList_Type, &us, &t_ns, &dt_ns, &n))
        return NULL;
    const Py_ssize_t len = PyList_GET_SIZE(ts);
    if (len == 0 || PyList_GET_SIZE(us) != len || n < 0) {
        PyErr_SetString(PyExc_ValueError, "half_end: knots and values of one non-zero length expected");
        return NULL;
    }
    PyObject *half = PyList_New(n), *end = PyList_New(n);
    if (!half || !end)
        goto fail;
#define T2(k) (2 * PyLong_AsLongLong(PyList_GET_ITEM(ts, (k))))
#define U(k) PyFloat_AsDouble(PyList_GET_ITEM(us, (k)))
    const Py_ssize_t top = len - 1;
    const long long base2 = 2 * t_ns, last2 = T2(top) - base2; /* doubled ns, relative to 2 t */
    const double last_u = U(top);
    Py_ssize_t k = top;
    while (k > 0 && T2(k - 1) - base2 >= dt_ns)
        k -= 1;
    /* the segment (k-1, k] in use, read once per segment: ta2, tb2 doubled relative ns, ua, ub m */
    long long ta2 = k > 0 ? T2(k - 1) - base2 : 0, tb2 = T2(k) - base2;
    double ua = k > 0 ? U(k - 1) : 0.0, ub = U(k);
    for (Py_ssize_t j = 1; j <= 2 * n; j++) {
        const long long q = j * dt_ns; /* doubled query time, ns, relative */
        double u;
        if (q >= last2) {
            u = last_u;
        } else {
            while (k < top && tb2 < q) {
                k += 1;
                ta2 = tb2;
                ua = ub;
                tb2 = T2(k) - base2;
                ub = U(k);
            }
            u = k == 0 ? ub : ua + (ub - ua) * ((double)(q - ta2) / (double)(tb2 - ta2));
        }
        if (PyErr_Occurred())
            goto fail;
        PyObject *o = PyFloat_FromDouble(u);
        if (!o)
            goto fail;
        PyList_SET_ITEM((j & 1) ? half : end, (j - 1) / 2, o);
    }
#undef T2
#undef U
    return Py_BuildValue("(NN)", half, end);
fail:
    Py_XDECREF(half);
    Py_XDECREF(end);
    return NULL;
}

/* main_coefficients(kern_mc, rel_u, rel_l) -> (C_m, Ct_pos, Ct_neg, locked): model._main_coefficients_py.
 * kern_mc = (t0, slope, t_max, g, R0, R1, n) of each channel, then S_lock, A_m, k_dyn. */
static double clamp_gap(double t, double t_max)
{
    const double y = 0.0 > t ? 0.0 : t; /* Python's max(t, 0.0), then min(y, t_max) */
    return t_max < y ? t_max : y;
}

static PyObject *main_coefficients(PyObject *self, PyObject *args)
{
    PyObject *kern;
    double rel_u, rel_l, k[17];
    (void)self;
    if (!PyArg_ParseTuple(args, "O!dd", &PyTuple_Type, &kern, &rel_u, &rel_l) || unpack(kern, 17, k, "kern_mc"))
        return NULL;
    const double *cu = k, *cl = k + 7; /* t0, slope, t_max, g, R0, R1, n */
    const double S_lock = k[14], A_m = k[15], k_dyn = k[16];
    const double tu = clamp_gap(cu[0] + cu[1] * rel_u, cu[2]); /* gaps (2.12) */
    const double tl = clamp_gap(cl[0] + cl[1] * rel_l, cl[2]);
    const double gu = cu[3] / log1p(2.0 * (cu[5] - cu[4]) / (2.0 * cu[4] - tu)); /* (2.5), phi / t^3 */
    const double gl = cl[3] / log1p(2.0 * (cl[5] - cl[4]) / (2.0 * cl[4] - tl));
    const double ph_u = gu * tu * tu * tu; /* (2.5), m^3/(Pa s) */
    const double ph_l = gl * tl * tl * tl;
    double S = cu[6] * ph_u + cl[6] * ph_l;
    const int locked = S <= S_lock;
    if (locked)
        S = S_lock;
    const double C_m = A_m * A_m / S; /* (2.10), N s/m */
    const double kk = k_dyn / (S * S * S);
    /* (2.11) with the exit areas a = pi t (2 R - t): R0 for V_m >= 0, R1 otherwise */
    double qu = gu * tu * tu / (M_PI * (2.0 * cu[4] - tu)), ql = gl * tl * tl / (M_PI * (2.0 * cl[4] - tl));
    const double Ct_pos = kk * (cu[6] * qu * qu * ph_u + cl[6] * ql * ql * ph_l);
    qu = gu * tu * tu / (M_PI * (2.0 * cu[5] - tu));
    ql = gl * tl * tl / (M_PI * (2.0 * cl[5] - tl));
    const double Ct_neg = kk * (cu[6] * qu * qu * ph_u + cl[6] * ql * ql * ph_l);
    return Py_BuildValue("(dddO)", C_m, Ct_pos, Ct_neg, locked ? Py_True : Py_False);
}

static PyMethodDef methods[] = {
    {"main_coefficients", main_coefficients, METH_VARARGS, "model._main_coefficients_py, compiled."},
    {"loop", loop, METH_VARARGS, "The stepping loop of Damper.advance (see model._loop_py)."},
    {"half_end", half_end, METH_VARARGS, "PiecewiseLinearInput.half_end, compiled."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "damper_ros.core._kernel",
                                    "The model's hot loops, compiled (same numbers as the Python).", -1,
                                    methods, NULL, NULL, NULL, NULL};

PyMODINIT_FUNC PyInit__kernel(void) { return PyModule_Create(&module); }
