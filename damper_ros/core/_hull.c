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
 * damper_ros.core._hull: the sample clock's lower convex hull (stamps.PythonHull), compiled.
 *
 * The same algorithm and the same integers as the Python reference: Andrew's monotone chain
 * one point at a time, the window and the vertex cap, the linear-programming line at the
 * points' mean abscissa (Moon, Skelly & Towsley 1999), the support line of a given slope
 * and the edge under an abscissa.  Every sample of input_stamp clock adds a point to two or
 * three hulls and reads their lines, which in Python is a fifth of the sample clock's cost.
 *
 * Points are int64 (ns and sequence numbers: the rmw's types); a point outside int64 is
 * refused with OverflowError (stamps.SampleTimes never passes one).  Differences are taken
 * in 128 bits and the orientation tests compare products of magnitudes below 2^64 in
 * unsigned 128 bits, so every comparison is exact, as Python's integers are.  A line is the
 * Python stamps.Line (a NamedTuple), made only when its defining vertices change.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <stdint.h>
#include <string.h>
#include "structmember.h"

typedef __int128 i128;
typedef unsigned __int128 u128;

static PyObject *LineType = NULL;  /* stamps.Line, bound by stamps at import (bind) */

/* the sign of a * b - c * d, exactly, for |a|, |b|, |c|, |d| < 2^64 */
static int cmp_products(i128 a, i128 b, i128 c, i128 d)
{
    const int sa = (a > 0) - (a < 0), sb = (b > 0) - (b < 0);
    const int sc = (c > 0) - (c < 0), sd = (d > 0) - (d < 0);
    const int s1 = sa * sb, s2 = sc * sd;
    if (s1 != s2)
        return s1 > s2 ? 1 : -1;
    if (s1 == 0)
        return 0;
    const u128 m1 = (u128)(a < 0 ? -a : a) * (u128)(b < 0 ? -b : b);
    const u128 m2 = (u128)(c < 0 ? -c : c) * (u128)(d < 0 ? -d : d);
    if (m1 == m2)
        return 0;
    return ((m1 > m2) ? 1 : -1) * s1;
}

/* a Python int of the 128-bit value v (|v| < 2^65) */
static PyObject *int_of(i128 v)
{
    if (v >= INT64_MIN && v <= INT64_MAX)
        return PyLong_FromLongLong((long long)v);
    const int neg = v < 0;
    const u128 m = neg ? (u128)(-v) : (u128)v;
    PyObject *hi = PyLong_FromUnsignedLongLong((unsigned long long)(m >> 64));
    PyObject *lo = PyLong_FromUnsignedLongLong((unsigned long long)m);
    PyObject *sh = PyLong_FromLong(64), *r = NULL, *t = NULL;
    if (hi && lo && sh && (t = PyNumber_Lshift(hi, sh)))
        r = PyNumber_Or(t, lo);
    Py_XDECREF(hi);
    Py_XDECREF(lo);
    Py_XDECREF(sh);
    Py_XDECREF(t);
    if (r && neg) {
        PyObject *n = PyNumber_Negative(r);
        Py_DECREF(r);
        r = n;
    }
    return r;
}

/* a Line(x0, y0, num, den) of Python ints (new reference) */
static PyObject *make_line(PyObject *x0, PyObject *y0, PyObject *num, PyObject *den)
{
    if (!LineType) {
        PyErr_SetString(PyExc_RuntimeError, "_hull: bind(Line) was not called");
        return NULL;
    }
    if (!x0 || !y0 || !num || !den)
        return NULL;
    PyObject *items = PyTuple_Pack(4, x0, y0, num, den);
    if (!items)
        return NULL;
    PyObject *args = PyTuple_Pack(1, items);
    Py_DECREF(items);
    if (!args)
        return NULL;
    /* tuple.__new__(Line, items): what the NamedTuple's own __new__ does */
    PyObject *line = PyTuple_Type.tp_new((PyTypeObject *)LineType, args, NULL);
    Py_DECREF(args);
    return line;
}

static PyObject *line_of(i128 x0, i128 y0, i128 num, i128 den)
{
    PyObject *a = int_of(x0), *b = int_of(y0), *c = int_of(num), *d = int_of(den);
    PyObject *line = make_line(a, b, c, d);
    Py_XDECREF(a);
    Py_XDECREF(b);
    Py_XDECREF(c);
    Py_XDECREF(d);
    return line;
}

typedef struct {
    PyObject_HEAD
    int64_t *x, *y;          /* the vertices: [start, start + n) */
    Py_ssize_t start, n, cap;
    long long window;        /* in y, ns */
    Py_ssize_t max_vertices;
    int64_t first_x;         /* the first kept point's x (the mean's left end) */
    int has_first;
    long long points;        /* points added since the start */
    PyObject *line;          /* the cached line of `key` (or NULL) */
    int64_t key[7];          /* kind, then the vertices that define the cached line */
    int fresh;               /* the cached line is the current one (no point since) */
} Hull;

static int Hull_init(Hull *self, PyObject *args, PyObject *kwds)
{
    static char *kwlist[] = {"window", "max_vertices", NULL};
    long long window = 10000000000LL;
    Py_ssize_t max_vertices = 512;
    if (!PyArg_ParseTupleAndKeywords(args, kwds, "|Ln", kwlist, &window, &max_vertices))
        return -1;
    if (max_vertices < 2) {
        PyErr_SetString(PyExc_ValueError, "max_vertices must be at least 2");
        return -1;
    }
    PyMem_Free(self->x);
    PyMem_Free(self->y);
    self->cap = 2 * max_vertices + 4;
    self->x = PyMem_Malloc(sizeof(int64_t) * self->cap);
    self->y = PyMem_Malloc(sizeof(int64_t) * self->cap);
    if (!self->x || !self->y) {
        PyErr_NoMemory();
        return -1;
    }
    self->start = self->n = 0;
    self->window = window;
    self->max_vertices = max_vertices;
    self->has_first = 0;
    self->points = 0;
    Py_CLEAR(self->line);
    self->fresh = 0;
    return 0;
}

static void Hull_dealloc(Hull *self)
{
    PyMem_Free(self->x);
    PyMem_Free(self->y);
    Py_CLEAR(self->line);
    Py_TYPE(self)->tp_free((PyObject *)self);
}

#define X(i) (self->x[self->start + (i)])
#define Y(i) (self->y[self->start + (i)])

static int as_i64(PyObject *o, int64_t *v)
{
    int overflow = 0;
    long long r = PyLong_AsLongLongAndOverflow(o, &overflow);
    if (overflow) {
        PyErr_SetString(PyExc_OverflowError, "hull point outside int64");
        return -1;
    }
    if (r == -1 && PyErr_Occurred())
        return -1;
    *v = r;
    return 0;
}

static PyObject *Hull_add(Hull *self, PyObject *const *args, Py_ssize_t nargs)
{
    int64_t x, y;
    if (nargs != 2) {
        PyErr_SetString(PyExc_TypeError, "add(x, y)");
        return NULL;
    }
    if (as_i64(args[0], &x) || as_i64(args[1], &y))
        return NULL;
    Py_ssize_t n = self->n;
    if (n && x <= X(n - 1)) {
        PyErr_Format(PyExc_ValueError, "hull abscissa %lld not after %lld", (long long)x,
                     (long long)X(n - 1));
        return NULL;
    }
    /* the newest vertex goes while it lies on or above the segment from the one before it
       to (x, y): the chain stays convex */
    while (n >= 2) {
        const i128 x1 = X(n - 2), y1 = Y(n - 2);
        if (cmp_products((i128)Y(n - 1) - y1, (i128)x - x1, (i128)y - y1, (i128)X(n - 1) - x1) < 0)
            break;
        n--;
    }
    if (self->start + n == self->cap) {  /* room at the end: the vertices to the front */
        memmove(self->x, self->x + self->start, sizeof(int64_t) * n);
        memmove(self->y, self->y + self->start, sizeof(int64_t) * n);
        self->start = 0;
    }
    X(n) = x;
    Y(n) = y;
    n++;
    if (!self->has_first) {
        self->first_x = x;
        self->has_first = 1;
    }
    const i128 floor = (i128)y - self->window;
    Py_ssize_t drop = 0;
    while (n - drop > 2 && (i128)Y(drop + 1) < floor)
        drop++;  /* the next vertex is older than the window: this one is not needed */
    if (n - self->max_vertices > drop)
        drop = n - self->max_vertices;
    if (drop) {
        self->start += drop;
        n -= drop;
        self->first_x = X(0);
    }
    self->n = n;
    self->points++;
    self->fresh = 0;
    Py_RETURN_NONE;
}

/* the first index whose x exceeds v (bisect_right) */
static Py_ssize_t bisect(const Hull *self, i128 v)
{
    Py_ssize_t lo = 0, hi = self->n;
    while (lo < hi) {
        const Py_ssize_t m = (lo + hi) / 2;
        if (v < (i128)X(m))
            hi = m;
        else
            lo = m + 1;
    }
    return lo;
}

static int same_key(const Hull *self, const int64_t *key, int len)
{
    return self->line && memcmp(self->key, key, sizeof(int64_t) * len) == 0;
}

static PyObject *Hull_line(Hull *self, PyObject *Py_UNUSED(ignored))
{
    const Py_ssize_t n = self->n;
    if (self->fresh || n < 2) {
        if (n < 2 || !self->line)
            Py_RETURN_NONE;
        Py_INCREF(self->line);
        return self->line;
    }
    const i128 mid2 = (i128)self->first_x + X(n - 1);  /* twice the mean abscissa */
    const i128 half = mid2 >> 1;                        /* floor division, as Python's // */
    Py_ssize_t j = bisect(self, half);
    if (j < 1)
        j = 1;
    if (j > n - 1)
        j = n - 1;
    int64_t key[7];
    PyObject *line;
    if ((mid2 & 1) == 0 && (i128)X(j - 1) == half && j >= 2) {
        /* the mean is a vertex: every slope between its two edges is optimal; the mean of
           the two (a late newest point tilts one edge of a few points) */
        const int64_t k[7] = {1, X(j - 2), Y(j - 2), X(j - 1), Y(j - 1), X(j), Y(j)};
        memcpy(key, k, sizeof key);
        if (same_key(self, key, 7))
            goto cached;
        const i128 a = (i128)Y(j - 1) - Y(j - 2), b = (i128)X(j - 1) - X(j - 2);
        const i128 c = (i128)Y(j) - Y(j - 1), d = (i128)X(j) - X(j - 1);
        PyObject *pa = int_of(a), *pb = int_of(b), *pc = int_of(c), *pd = int_of(d);
        PyObject *ad = NULL, *cb = NULL, *num = NULL, *bd = NULL, *den = NULL, *two = NULL;
        if (pa && pb && pc && pd && (ad = PyNumber_Multiply(pa, pd)) &&
            (cb = PyNumber_Multiply(pc, pb)) && (num = PyNumber_Add(ad, cb)) &&
            (bd = PyNumber_Multiply(pb, pd)) && (two = PyLong_FromLong(2)))
            den = PyNumber_Multiply(two, bd);
        PyObject *x0 = int_of(X(j - 1)), *y0 = int_of(Y(j - 1));
        line = den ? make_line(x0, y0, num, den) : NULL;
        Py_XDECREF(pa); Py_XDECREF(pb); Py_XDECREF(pc); Py_XDECREF(pd);
        Py_XDECREF(ad); Py_XDECREF(cb); Py_XDECREF(num); Py_XDECREF(bd);
        Py_XDECREF(den); Py_XDECREF(two); Py_XDECREF(x0); Py_XDECREF(y0);
    } else {
        const int64_t k[7] = {0, X(j - 1), Y(j - 1), X(j), Y(j), 0, 0};
        memcpy(key, k, sizeof key);
        if (same_key(self, key, 7))
            goto cached;
        line = line_of(X(j - 1), Y(j - 1), (i128)Y(j) - Y(j - 1), (i128)X(j) - X(j - 1));
    }
    if (!line)
        return NULL;
    Py_XSETREF(self->line, line);
    memcpy(self->key, key, sizeof key);
cached:
    self->fresh = 1;
    Py_INCREF(self->line);
    return self->line;
}

/* the sign of dy * den - num * dx for Python-int num, den (any size) */
static int edge_below(i128 dy, i128 dx, PyObject *num, PyObject *den, int64_t n64,
                      int64_t d64, int small, int *err)
{
    if (small)
        return cmp_products(dy, d64, n64, dx) < 0;
    PyObject *pdy = int_of(dy), *pdx = int_of(dx), *l = NULL, *r = NULL;
    int below = -1;
    if (pdy && pdx && (l = PyNumber_Multiply(pdy, den)) && (r = PyNumber_Multiply(num, pdx)))
        below = PyObject_RichCompareBool(l, r, Py_LT);
    Py_XDECREF(pdy); Py_XDECREF(pdx); Py_XDECREF(l); Py_XDECREF(r);
    if (below < 0)
        *err = 1;
    return below > 0;
}

static PyObject *Hull_support(Hull *self, PyObject *const *args, Py_ssize_t nargs)
{
    if (nargs != 2 || !PyLong_Check(args[0]) || !PyLong_Check(args[1])) {
        PyErr_SetString(PyExc_TypeError, "support(num, den): two ints");
        return NULL;
    }
    if (self->n == 0) {
        PyErr_SetString(PyExc_IndexError, "support of an empty hull");
        return NULL;
    }
    PyObject *num = args[0], *den = args[1];
    int o1 = 0, o2 = 0, err = 0;
    const long long n64 = PyLong_AsLongLongAndOverflow(num, &o1);
    const long long d64 = PyLong_AsLongLongAndOverflow(den, &o2);
    const int small = !o1 && !o2;
    Py_ssize_t lo = 0, hi = self->n - 1;  /* the vertex where the edges' slopes pass num/den */
    while (lo < hi) {
        const Py_ssize_t m = (lo + hi) / 2;
        if (edge_below((i128)Y(m + 1) - Y(m), (i128)X(m + 1) - X(m), num, den, n64, d64, small,
                       &err))
            lo = m + 1;
        else
            hi = m;
        if (err)
            return NULL;
    }
    PyObject *x0 = int_of(X(lo)), *y0 = int_of(Y(lo));
    PyObject *line = make_line(x0, y0, num, den);
    Py_XDECREF(x0);
    Py_XDECREF(y0);
    return line;
}

static PyObject *Hull_edge_at(Hull *self, PyObject *arg)
{
    int64_t x;
    if (as_i64(arg, &x))
        return NULL;
    if (self->n < 2) {
        PyErr_SetString(PyExc_IndexError, "edge of a hull of fewer than two vertices");
        return NULL;
    }
    Py_ssize_t j = bisect(self, x);
    if (j < 1)
        j = 1;
    if (j > self->n - 1)
        j = self->n - 1;
    return line_of(X(j - 1), Y(j - 1), (i128)Y(j) - Y(j - 1), (i128)X(j) - X(j - 1));
}

static PyObject *Hull_vertices(Hull *self, PyObject *Py_UNUSED(ignored))
{
    PyObject *out = PyList_New(self->n);
    if (!out)
        return NULL;
    for (Py_ssize_t i = 0; i < self->n; i++) {
        PyObject *p = Py_BuildValue("(LL)", (long long)X(i), (long long)Y(i));
        if (!p) {
            Py_DECREF(out);
            return NULL;
        }
        PyList_SET_ITEM(out, i, p);
    }
    return out;
}

static PyObject *Hull_get_last(Hull *self, void *Py_UNUSED(closure))
{
    if (!self->n) {
        PyErr_SetString(PyExc_IndexError, "last of an empty hull");
        return NULL;
    }
    return Py_BuildValue("(LL)", (long long)X(self->n - 1), (long long)Y(self->n - 1));
}

static PyObject *Hull_get_span(Hull *self, void *Py_UNUSED(closure))
{
    return self->n ? int_of((i128)X(self->n - 1) - X(0)) : PyLong_FromLong(0);
}

static Py_ssize_t Hull_len(Hull *self) { return self->n; }

static PyMethodDef Hull_methods[] = {
    {"add", (PyCFunction)(void (*)(void))Hull_add, METH_FASTCALL,
     "Add a point; x must exceed the newest point's."},
    {"line", (PyCFunction)Hull_line, METH_NOARGS,
     "Return the linear-programming line, or None with fewer than two vertices."},
    {"support", (PyCFunction)(void (*)(void))Hull_support, METH_FASTCALL,
     "Return the lowest line of slope num / den under every kept point."},
    {"edge_at", (PyCFunction)Hull_edge_at, METH_O,
     "Return the line of the hull's edge over x (the end edges beyond the span)."},
    {"vertices", (PyCFunction)Hull_vertices, METH_NOARGS, "Return the vertices, [(x, y), ...]."},
    {NULL, NULL, 0, NULL},
};

static PyMemberDef Hull_members[] = {
    {"points", T_LONGLONG, offsetof(Hull, points), READONLY, "points added since the start"},
    {"window", T_LONGLONG, offsetof(Hull, window), READONLY, "the span of y kept, ns"},
    {"max_vertices", T_PYSSIZET, offsetof(Hull, max_vertices), READONLY, "the vertex cap"},
    {NULL, 0, 0, 0, NULL},
};

static PyGetSetDef Hull_getset[] = {
    {"last", (getter)Hull_get_last, NULL, "the newest point", NULL},
    {"span", (getter)Hull_get_span, NULL, "the x extent of the kept points", NULL},
    {NULL, NULL, NULL, NULL, NULL},
};

static PySequenceMethods Hull_as_sequence = {.sq_length = (lenfunc)Hull_len};

static PyTypeObject HullType = {
    PyVarObject_HEAD_INIT(NULL, 0)
    .tp_name = "damper_ros.core._hull.Hull",
    .tp_doc = "The lower convex hull of points arriving with increasing x (stamps.PythonHull).",
    .tp_basicsize = sizeof(Hull),
    .tp_flags = Py_TPFLAGS_DEFAULT | Py_TPFLAGS_BASETYPE,
    .tp_new = PyType_GenericNew,
    .tp_init = (initproc)Hull_init,
    .tp_dealloc = (destructor)Hull_dealloc,
    .tp_methods = Hull_methods,
    .tp_members = Hull_members,
    .tp_getset = Hull_getset,
    .tp_as_sequence = &Hull_as_sequence,
};

/* floor(a / b) for b > 0 */
static i128 floor_div(i128 a, i128 b)
{
    i128 q = a / b;
    if ((a % b != 0) && (a < 0))
        q--;
    return q;
}

/* Line.value(self, x): y0 + ((x - x0) num 2 + den) // (2 den), the reference's integers */
static PyObject *line_value(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    if (nargs != 1 || !PyTuple_Check(self) || PyTuple_GET_SIZE(self) != 4) {
        PyErr_SetString(PyExc_TypeError, "Line.value(x)");
        return NULL;
    }
    PyObject *x0 = PyTuple_GET_ITEM(self, 0), *y0 = PyTuple_GET_ITEM(self, 1);
    PyObject *num = PyTuple_GET_ITEM(self, 2), *den = PyTuple_GET_ITEM(self, 3);
    int o[5] = {0, 0, 0, 0, 0};
    const long long vx = PyLong_Check(args[0]) ? PyLong_AsLongLongAndOverflow(args[0], &o[0]) : (o[0] = 1);
    const long long vx0 = PyLong_Check(x0) ? PyLong_AsLongLongAndOverflow(x0, &o[1]) : (o[1] = 1);
    const long long vy0 = PyLong_Check(y0) ? PyLong_AsLongLongAndOverflow(y0, &o[2]) : (o[2] = 1);
    const long long vn = PyLong_Check(num) ? PyLong_AsLongLongAndOverflow(num, &o[3]) : (o[3] = 1);
    const long long vd = PyLong_Check(den) ? PyLong_AsLongLongAndOverflow(den, &o[4]) : (o[4] = 1);
    if (PyErr_Occurred())
        return NULL;
    const i128 dx = (i128)vx - vx0;
    const i128 lim = (i128)1 << 61;
    if (!(o[0] | o[1] | o[2] | o[3] | o[4]) && vd > 0 && dx < lim && dx > -lim && vn < lim &&
        vn > -lim) {
        /* |dx num 2 + den| < 2^125: exact in 128 bits */
        const i128 r = (i128)vy0 + floor_div(dx * vn * 2 + vd, (i128)2 * vd);
        return int_of(r);
    }
    /* anything else (big integers, a negative den): Python's integers, as the reference */
    PyObject *d = NULL, *t = NULL, *two = PyLong_FromLong(2), *u = NULL, *w = NULL, *q = NULL;
    PyObject *dd = NULL, *r = NULL;
    if (two && (d = PyNumber_Subtract(args[0], x0)) && (t = PyNumber_Multiply(d, num)) &&
        (u = PyNumber_Multiply(t, two)) && (w = PyNumber_Add(u, den)) &&
        (dd = PyNumber_Multiply(two, den)) && (q = PyNumber_FloorDivide(w, dd)))
        r = PyNumber_Add(y0, q);
    Py_XDECREF(d); Py_XDECREF(t); Py_XDECREF(two); Py_XDECREF(u);
    Py_XDECREF(w); Py_XDECREF(q); Py_XDECREF(dd);
    return r;
}

static PyMethodDef line_value_def = {
    "value", (PyCFunction)(void (*)(void))line_value, METH_FASTCALL,
    "Return y at x, rounded half up (exact integer arithmetic; stamps.Line.value compiled)."};

static PyObject *bind(PyObject *Py_UNUSED(module), PyObject *line_type)
{
    if (!PyType_Check(line_type) || !PyType_IsSubtype((PyTypeObject *)line_type, &PyTuple_Type)) {
        PyErr_SetString(PyExc_TypeError, "bind(Line): a tuple subclass");
        return NULL;
    }
    Py_INCREF(line_type);
    Py_XSETREF(LineType, line_type);
    /* Line.value compiled: a method of Line, bound as the Python one is */
    return PyDescr_NewMethod((PyTypeObject *)line_type, &line_value_def);
}

static PyMethodDef methods[] = {
    {"bind", bind, METH_O, "Make the hulls' lines of this type (stamps.Line); return its value method, compiled."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "damper_ros.core._hull",
                                    "The sample clock's lower hull, compiled (same integers as the Python).",
                                    -1, methods, NULL, NULL, NULL, NULL};

PyMODINIT_FUNC PyInit__hull(void)
{
    if (PyType_Ready(&HullType) < 0)
        return NULL;
    PyObject *m = PyModule_Create(&module);
    if (!m)
        return NULL;
    Py_INCREF(&HullType);
    if (PyModule_AddObject(m, "Hull", (PyObject *)&HullType) < 0) {
        Py_DECREF(&HullType);
        Py_DECREF(m);
        return NULL;
    }
    return m;
}
