/*
 * Compiled loops of the planning core: a request's checks, the repeated-waypoint test, the
 * split of an input's poses, the sign alignment, the cubic spline solve, the spline norm bounds,
 * the pose sampling (blocks of ticks too) with its checks, the optimal timing's stages, tops,
 * passes and sampling, where two splines last differ, and a PoseArray's CDR header and its
 * default plan with its first ticks in one call (core/kernels.py holds the numpy twins and the
 * dispatch; that plan's twin is the general path of replan.py; each function here does the
 * same arithmetic in the same order, but for sums of products that numpy orders its own way:
 * the norm bounds, the sign test's dot products).
 *
 * Arrays come in through the buffer protocol as C-contiguous float64 (checked), CDR as bytes;
 * the caller allocates the outputs. No numpy headers: the module builds with a C compiler alone.
 * Built with -ffp-contract=off so that no multiply-add is fused (the numpy twins round each
 * product).
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdint.h>
#include <string.h>

typedef struct {
    Py_buffer view;
    double *data;
    Py_ssize_t size;        /* number of doubles */
} Array;

/* A buffer format of native float64: "d", or with a byte order that is this machine's. */
static int native_double(const char *format)
{
    const unsigned one = 1;
    int little = *(const unsigned char *)&one == 1;
    if (format == NULL)
        return 0;
    if (format[0] == '@' || format[0] == '=' || format[0] == (little ? '<' : '>') ||
            (!little && format[0] == '!'))
        format++;
    return strcmp(format, "d") == 0;
}

static int take(PyObject *object, Array *array, int writable)
{
    int flags = PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | (writable ? PyBUF_WRITABLE : 0);
    if (PyObject_GetBuffer(object, &array->view, flags) < 0)
        return -1;
    if (array->view.itemsize != 8 || !native_double(array->view.format)) {
        PyBuffer_Release(&array->view);
        PyErr_SetString(PyExc_TypeError, "kernels: arrays must be float64");
        return -1;
    }
    array->data = (double *)array->view.buf;
    array->size = array->view.len / 8;
    return 0;
}

static void release(Array *arrays, int count)
{
    for (int k = 0; k < count; k++)
        if (arrays[k].view.obj != NULL)
            PyBuffer_Release(&arrays[k].view);
}

static int take_all(PyObject **objects, Array *arrays, int count, int first_writable)
{
    for (int k = 0; k < count; k++)
        arrays[k].view.obj = NULL;
    for (int k = 0; k < count; k++)
        if (take(objects[k], &arrays[k], k >= first_writable) < 0) {
            release(arrays, count);
            return -1;
        }
    return 0;
}

static PyObject *size_error(Array *arrays, int count, const char *what)
{
    release(arrays, count);
    PyErr_Format(PyExc_ValueError, "kernels: %s", what);
    return NULL;
}

/*
 * LAPACK's dgtsv, step for step (partial pivoting by rows, as its reference code), for nrhs
 * right-hand sides at once: solves the tridiagonal system of size n in place of b (nrhs, n),
 * right-hand side j at b + j * n. Each one takes exactly the operations it would take alone
 * (dgtsv computes each multiplier once and applies it to every column). dl (n - 1), d (n),
 * du (n - 1) are overwritten. Returns 0, or the 1-based index of a zero pivot.
 */
static int gtsv(Py_ssize_t n, Py_ssize_t nrhs, double *dl, double *d, double *du, double *b)
{
    for (Py_ssize_t i = 0; i < n - 1; i++) {
        if (fabs(d[i]) >= fabs(dl[i])) {
            if (d[i] == 0.0)
                return (int)i + 1;
            double factor = dl[i] / d[i];
            d[i + 1] = d[i + 1] - factor * du[i];
            for (Py_ssize_t j = 0; j < nrhs; j++) {
                double *x = b + j * n;
                x[i + 1] = x[i + 1] - factor * x[i];
            }
            if (i < n - 2)
                dl[i] = 0.0;
        } else {
            double factor = d[i] / dl[i], temp = d[i + 1];
            d[i] = dl[i];
            d[i + 1] = du[i] - factor * temp;
            if (i < n - 2) {
                dl[i] = du[i + 1];
                du[i + 1] = -factor * dl[i];
            }
            du[i] = temp;
            for (Py_ssize_t j = 0; j < nrhs; j++) {
                double *x = b + j * n, swap = x[i];
                x[i] = x[i + 1];
                x[i + 1] = swap - factor * x[i + 1];
            }
        }
    }
    if (d[n - 1] == 0.0)
        return (int)n;
    for (Py_ssize_t j = 0; j < nrhs; j++) {
        double *x = b + j * n;
        x[n - 1] = x[n - 1] / d[n - 1];
        if (n > 1)
            x[n - 2] = (x[n - 2] - du[n - 2] * x[n - 1]) / d[n - 2];
        for (Py_ssize_t i = n - 3; i >= 0; i--)
            x[i] = (x[i] - du[i] * x[i + 1] - dl[i] * x[i + 2]) / d[i];
    }
    return 0;
}

/*
 * The clamped cubic spline of d components through (t, y), as core/spline.py: the knot slopes
 * of the tridiagonal system (solved as LAPACK's dgtsv solves it, all components at once), then
 * a, b, c, d of every segment into columns (4, d, n - 1). y (d, n), s0 and s1 (d,) the end
 * slopes. Returns 0, k > 0 where pivot k is zero (the slopes are then left unsolved), or -1
 * without memory.
 */
static int solve_spline(Py_ssize_t n, Py_ssize_t d, const double *t, const double *y,
                        const double *s0, const double *s1, double *columns)
{
    Py_ssize_t m = n - 1, unknowns = n - 2;
    Py_ssize_t u = unknowns > 0 ? unknowns : 0;
    /* h (m), lower, diagonal, upper (u each), then per component delta (m), rhs (u) */
    double *work = PyMem_RawMalloc(sizeof(double) * (size_t)(m + 3 * u + d * (m + u) + 1));
    if (work == NULL)
        return -1;
    double *h = work, *lower = h + m, *diagonal = lower + u, *upper = diagonal + u,
           *deltas = upper + u, *rhss = deltas + d * m;
    for (Py_ssize_t k = 0; k < m; k++)
        h[k] = t[k + 1] - t[k];
    for (Py_ssize_t k = 0; k < unknowns; k++) {
        diagonal[k] = 2.0 * (h[k] + h[k + 1]);
        if (k < unknowns - 1) {
            lower[k] = h[k + 2];
            upper[k] = h[k];
        }
    }
    /* Component i's interior slopes solve rows k: h[k + 1] m_k + 2 (h[k] + h[k + 1]) m_k+1 +
     * h[k] m_k+2 = rhs[k], from the given end slopes m_0, m_n-1. */
    for (Py_ssize_t i = 0; i < d; i++) {
        const double *row = y + i * n;
        double *delta = deltas + i * m, *rhs = rhss + i * u;
        for (Py_ssize_t k = 0; k < m; k++) {
            delta[k] = row[k + 1] - row[k];
            delta[k] /= h[k];
        }
        if (unknowns > 0) {
            for (Py_ssize_t k = 0; k < unknowns; k++) {
                double value = h[k + 1] * delta[k];
                value += h[k] * delta[k + 1];
                rhs[k] = value * 3.0;
            }
            rhs[0] -= h[1] * s0[i];
            rhs[unknowns - 1] -= h[m - 2] * s1[i];
            if (unknowns == 1)
                rhs[0] = rhs[0] / diagonal[0];
        }
    }
    int info = unknowns > 1 ? gtsv(unknowns, d, lower, diagonal, upper, rhss) : 0;
    for (Py_ssize_t i = 0; i < d && info == 0; i++) {
        const double *row = y + i * n, *delta = deltas + i * m, *inner = rhss + i * u;
        /* slope k: the given ends, the solved interior between them */
#define SLOPE(k) ((k) == 0 ? s0[i] : (k) == n - 1 ? s1[i] : inner[(k) - 1])
        double *ca = columns + i * m, *cb = columns + (d + i) * m, *cc = columns + (2 * d + i) * m,
               *cd = columns + (3 * d + i) * m;
        for (Py_ssize_t k = 0; k < m; k++) {
            ca[k] = row[k];
            double here = SLOPE(k), next = SLOPE(k + 1);
            cb[k] = here;
            cc[k] = (3.0 * delta[k] - 2.0 * here - next) / h[k];
            cd[k] = (here + next - 2.0 * delta[k]) / (h[k] * h[k]);
        }
#undef SLOPE
    }
    PyMem_RawFree(work);
    return info;
}

/*
 * spline(times (n,), y (d, n), start (d,), end (d,), columns (4, d, n - 1)) -> info
 *
 * solve_spline's coefficients; info: 0, or k > 0 where pivot k is zero.
 */
static PyObject *spline(PyObject *self, PyObject *args)
{
    PyObject *objects[5];
    Array a[5];
    if (!PyArg_ParseTuple(args, "OOOOO", &objects[0], &objects[1], &objects[2], &objects[3],
                          &objects[4]))
        return NULL;
    if (take_all(objects, a, 5, 4) < 0)
        return NULL;
    Py_ssize_t n = a[0].size, d = a[2].size, m = n - 1;
    if (n < 2 || a[1].size != d * n || a[3].size != d || a[4].size != 4 * d * m)
        return size_error(a, 5, "spline: sizes do not match");
    int info = solve_spline(n, d, a[0].data, a[1].data, a[2].data, a[3].data, a[4].data);
    release(a, 5);
    if (info < 0)
        return PyErr_NoMemory();
    return PyLong_FromLong(info);
}

/* Bernstein coefficients of degree 6 from the power basis: b_j = sum_k<=j C(j,k)/C(6,k) a_k. */
static const double BINOMIAL[7] = {1.0, 6.0, 15.0, 20.0, 15.0, 6.0, 1.0};

static double choose(int j, int k)
{
    double value = 1.0;
    for (int i = 1; i <= k; i++)
        value = value * (double)(j - k + i) / (double)i;
    return value;
}

/*
 * For components first .. first + 3 (the quaternion spline) of columns (4, D, n - 1) on t (n,),
 * per segment: the sum S of |p_i|, the smallest Bernstein coefficient b of |z(tau)|^2 (a lower
 * bound on [0, 1]) and the slack resolution S^2 of its rounding. Where b - slack >= min_squared
 * the bound is sqrt(max(b - slack, 0)); the other segments ("suspects", their indexes in
 * suspects[:count]) need their exact minimum (orientation.py's _segment_norm_bounds). Returns
 * count.
 */
static Py_ssize_t bound_norms(Py_ssize_t n, Py_ssize_t components, Py_ssize_t first,
                              const double *t, const double *columns, double min_squared,
                              double resolution, double *bounds, double *scale, double *suspects)
{
    Py_ssize_t m = n - 1, count = 0;
    double weight[7][7];
    for (int j = 0; j < 7; j++)
        for (int k = 0; k < 7; k++)
            weight[j][k] = k <= j ? choose(j, k) / BINOMIAL[k] : 0.0;
    for (Py_ssize_t s = 0; s < m; s++) {
        double h = t[s + 1] - t[s], power[4][4], pairs[4][4], poly[7] = {0};
        double hp[4] = {1.0, h, h * h, pow(h, 3.0)};
        for (int i = 0; i < 4; i++)
            for (int c = 0; c < 4; c++)
                power[i][c] = columns[(i * components + first + c) * m + s] * hp[i];
        for (int i = 0; i < 4; i++)
            for (int j = 0; j < 4; j++) {
                double dot = 0.0;
                for (int c = 0; c < 4; c++)
                    dot += power[i][c] * power[j][c];
                pairs[i][j] = dot;
            }
        double sum = 0.0;
        for (int i = 0; i < 4; i++)
            sum += sqrt(pairs[i][i] > 0.0 ? pairs[i][i] : 0.0);
        scale[s] = sum;
        for (int i = 0; i < 4; i++)
            for (int j = 0; j < 4; j++)
                poly[i + j] += pairs[i][j];
        double low = INFINITY;
        for (int j = 0; j < 7; j++) {
            double b = 0.0;
            for (int k = 0; k <= j; k++)
                b += weight[j][k] * poly[k];
            if (b < low)
                low = b;
        }
        double room = low - resolution * (sum * sum);
        if (room < min_squared)
            suspects[count++] = (double)s;
        bounds[s] = sqrt(room > 0.0 || isnan(room) ? room : 0.0);
    }
    return count;
}

/*
 * norm_bounds(times (n,), columns (4, D, n - 1), first, min_squared, resolution,
 *             bounds (n - 1,), scale (n - 1,), suspects (n - 1,)) -> count
 *
 * bound_norms of components first .. first + 3.
 */
static PyObject *norm_bounds(PyObject *self, PyObject *args)
{
    PyObject *objects[5];
    Array a[5];
    Py_ssize_t first;
    double min_squared, resolution;
    if (!PyArg_ParseTuple(args, "OOnddOOO", &objects[0], &objects[1], &first, &min_squared,
                          &resolution, &objects[2], &objects[3], &objects[4]))
        return NULL;
    if (take_all(objects, a, 5, 2) < 0)
        return NULL;
    Py_ssize_t n = a[0].size, m = n - 1;
    Py_ssize_t components = m > 0 ? a[1].size / (4 * m) : 0;
    if (n < 2 || a[1].size != 4 * components * m || first < 0 || first + 4 > components ||
            a[2].size != m || a[3].size != m || a[4].size != m)
        return size_error(a, 5, "norm_bounds: sizes do not match");
    Py_ssize_t count = bound_norms(n, components, first, a[0].data, a[1].data, min_squared,
                                   resolution, a[2].data, a[3].data, a[4].data);
    release(a, 5);
    return PyLong_FromSsize_t(count);
}

/* E(z) a (eq. 8), as core/orientation.py's _times_e. */
static void times_e(const double *z, const double *a, double *out)
{
    double w = z[0], x = z[1], y = z[2], zz = z[3];
    out[0] = w * a[1] - x * a[0] + y * a[3] - zz * a[2];
    out[1] = w * a[2] - y * a[0] + zz * a[1] - x * a[3];
    out[2] = w * a[3] - zz * a[0] + x * a[2] - y * a[1];
}

/* searchsorted(values, x, side='right') of sorted values (count,): NaN x after them all. */
static Py_ssize_t right_of(const double *values, Py_ssize_t count, double x)
{
    Py_ssize_t low = 0, high = count;
    while (low < high) {
        Py_ssize_t mid = low + (high - low) / 2;
        if (x < values[mid])
            high = mid;
        else
            low = mid + 1;
    }
    return low;
}

/*
 * searchsorted(knots, clamped, side='right') - 1 of knots (n,) sorted, at most n - 2 (NaN: n - 2,
 * where searchsorted puts it): ``hint`` (0 .. n - 2) first, the segment of the sample before.
 */
static Py_ssize_t segment_of(const double *knots, Py_ssize_t n, double clamped, Py_ssize_t hint)
{
    if (isnan(clamped))
        return n - 2;
    if (knots[hint] <= clamped && (hint == n - 2 || clamped < knots[hint + 1]))
        return hint;
    Py_ssize_t low = right_of(knots, n, clamped);
    return low - 1 > n - 2 ? n - 2 : low - 1;
}

/*
 * The 7-component pose spline (p, then the raw quaternion z; columns (4, 7, n - 1) on knots
 * (n,) from 0) at time, in segment *segment (segment_of, hinted by its value before): one
 * Horner pass, the value, first and second derivative of every component, or (``full`` 0) the
 * values of z and the first derivatives only. Outside [knots[0], knots[n - 1]] the end is held
 * at rest.
 */
static void spline_at(const double *knots, Py_ssize_t n, const double *columns, double time,
                      int full, Py_ssize_t *segment, double *value, double *first,
                      double *second)
{
    Py_ssize_t segments = n - 1;
    double t0 = knots[0], tn = knots[n - 1], clamped = time > t0 ? time : t0;
    clamped = clamped < tn ? clamped : tn;
    if (isnan(time))
        clamped = time;
    Py_ssize_t s = *segment = segment_of(knots, n, clamped, *segment);
    double dt = clamped - knots[s];
    int outside = time < t0 || time > tn;
    for (int c = 0; c < 7; c++) {
        double ca = columns[c * segments + s], cb = columns[(7 + c) * segments + s],
               cc = columns[(14 + c) * segments + s], cd = columns[(21 + c) * segments + s];
        double d3 = 3.0 * cd;
        if (full || c >= 3)
            value[c] = ca + dt * (cb + dt * (cc + dt * cd));
        first[c] = outside ? 0.0 : cb + dt * (2.0 * cc + dt * d3);
        if (full)
            second[c] = outside ? 0.0 : 2.0 * cc + (2.0 * dt) * d3;
    }
}

/*
 * omega = 2 E(z) z' / |z|^2 (eq. 11) and alpha of z, z', z'' (4,) each, as core/orientation.py's
 * normalised_kinematics (alpha NULL: omega only); returns 1 / |z|^2.
 */
static double angular(const double *z, const double *zd, const double *zdd, double *omega,
                      double *alpha)
{
    double inverse = 1.0 / (z[0] * z[0] + z[1] * z[1] + z[2] * z[2] + z[3] * z[3]);
    double twice = 2.0 * inverse;
    times_e(z, zd, omega);
    for (int c = 0; c < 3; c++)
        omega[c] *= twice;
    if (alpha == NULL)
        return inverse;
    double rate = z[0] * zd[0] + z[1] * zd[1] + z[2] * zd[2] + z[3] * zd[3];
    rate *= twice;
    times_e(z, zdd, alpha);
    for (int c = 0; c < 3; c++) {
        alpha[c] *= twice;
        alpha[c] -= omega[c] * rate;
    }
    return inverse;
}

/*
 * The pose spline at time as a row p, q, v, omega, a, alpha (spline_at, angular); *segment is
 * spline_at's hint, the segment of the sample before.
 */
static void pose_row(const double *knots, Py_ssize_t n, const double *columns, double time,
                     Py_ssize_t *segment, double *row)
{
    double value[7], first[7], second[7], omega[3], alpha[3];
    spline_at(knots, n, columns, time, 1, segment, value, first, second);
    double *z = value + 3;
    double root = sqrt(angular(z, first + 3, second + 3, omega, alpha));
    for (int c = 0; c < 3; c++) {
        row[c] = value[c];
        row[7 + c] = first[c];
        row[10 + c] = omega[c];
        row[13 + c] = second[c];
        row[16 + c] = alpha[c];
    }
    for (int c = 0; c < 4; c++)
        row[3 + c] = z[c] * root;
}

/*
 * pose(times (n,), columns (4, 7, n - 1), t (m,), rows (m, 19))
 *
 * The 7-component pose spline (p, then the raw quaternion z) at t (on the clock of times,
 * which starts at 0), written as rows p, q, v, omega, a, alpha (pose_row).
 */
static PyObject *pose(PyObject *self, PyObject *args)
{
    PyObject *objects[4];
    Array a[4];
    if (!PyArg_ParseTuple(args, "OOOO", &objects[0], &objects[1], &objects[2], &objects[3]))
        return NULL;
    if (take_all(objects, a, 4, 3) < 0)
        return NULL;
    Py_ssize_t n = a[0].size, samples = a[2].size, segment = 0;
    if (n < 2 || a[1].size != 28 * (n - 1) || a[3].size != 19 * samples)
        return size_error(a, 4, "pose: sizes do not match");
    for (Py_ssize_t r = 0; r < samples; r++)
        pose_row(a[0].data, n, a[1].data, a[2].data[r], &segment, a[3].data + 19 * r);
    release(a, 4);
    Py_RETURN_NONE;
}

/*
 * The optimal timing's stage set-up (retime.py, R2 to R4; kernels.py's stage_set_up is the
 * numpy twin). NaN-propagating minimum as np.minimum, NaN-ignoring as np.fmin.
 */
/* The acceleration ellipses of a stage: 3 for each of the two acceleration limits that is set. */
static Py_ssize_t ellipse_count(const double *limits)
{
    return 3 * ((limits[3] > 0.0) + (limits[4] > 0.0));
}

static double least(double a, double b)
{
    return isnan(a) ? a : isnan(b) ? b : a < b ? a : b;
}

static double least_number(double a, double b)
{
    return isnan(a) ? b : isnan(b) ? a : a < b ? a : b;
}

/* Rows of 3-vectors: component c of row r at base + r * row + c * column (bytes). */
typedef struct {
    const char *base;
    Py_ssize_t row, column;
} Rows;

/* A (rows, 3) float64 array of any strides (a column view of a wider sample array). */
typedef struct {
    Py_buffer view;
    Py_ssize_t rows;
} Vectors;

static void release_vectors(Vectors *vectors, int count)
{
    for (int k = 0; k < count; k++)
        PyBuffer_Release(&vectors[k].view);
}

/* Take count arrays of vectors (read-only); on failure none is held. */
static int take_vectors(PyObject **objects, Vectors *vectors, int count)
{
    for (int k = 0; k < count; k++) {
        if (PyObject_GetBuffer(objects[k], &vectors[k].view, PyBUF_STRIDES | PyBUF_FORMAT) < 0) {
            release_vectors(vectors, k);
            return -1;
        }
        Py_buffer *view = &vectors[k].view;
        if (view->itemsize != 8 || !native_double(view->format) || view->ndim != 2 ||
                view->shape[1] != 3) {
            release_vectors(vectors, k + 1);
            PyErr_SetString(PyExc_TypeError, "kernels: samples must be float64 of shape (n, 3)");
            return -1;
        }
        vectors[k].rows = view->shape[0];
    }
    return 0;
}

/* Row ``row`` of the vectors. */
static void vector_at(const Rows *rows, Py_ssize_t row, double *out)
{
    const char *base = rows->base + row * rows->row;
    for (int c = 0; c < 3; c++)
        out[c] = *(const double *)(base + c * rows->column);
}

/* u.w of 3-vectors, summed in the order numpy's einsum sums three products (the plans before). */
static double dot(const double *u, const double *w)
{
    return (u[0] * w[0] + u[2] * w[2]) + u[1] * w[1];
}

/* x's cap of R2 at a sample of v_s, omega_s: min(r^2, W^2 / |omega_s|^2, V^2 / |v_s|^2). */
static double velocity_cap(const double *v, const double *omega, const double *limits)
{
    double cap = limits[2] * limits[2];
    for (int k = 0; k < 2; k++) {
        if (!(limits[k] > 0.0))         /* 0: no limit */
            continue;
        const double *u = k == 0 ? omega : v;
        cap = least(cap, limits[k] * limits[k] / dot(u, u));
    }
    return cap;
}

/*
 * The ellipse R4 (xx, xy, yy, det) of first, second (omega_s, alpha_s or v_s, a_s) at fraction,
 * of a stage of length d (half = 1 / (2 d)) and the limit A (scale = 1 / A): u = first half
 * scale, w = second scale, a = u + fraction w, c = (1 - fraction) w - u.
 */
static void cone(const double *first, const double *second, double half, double scale,
                 double fraction, double *out)
{
    double a[3], c[3], u[3], w[3], cross[3];
    for (int k = 0; k < 3; k++) {
        u[k] = first[k] * half * scale;
        w[k] = second[k] * scale;
        a[k] = u[k] + fraction * w[k];
        c[k] = (1.0 - fraction) * w[k] - u[k];
    }
    cross[0] = u[1] * w[2] - u[2] * w[1];
    cross[1] = u[2] * w[0] - u[0] * w[2];
    cross[2] = u[0] * w[1] - u[1] * w[0];
    out[0] = dot(c, c);
    out[1] = dot(a, c);
    out[2] = dot(a, a);
    out[3] = dot(cross, cross);
}

/*
 * The set-up of stage_set_up's N stages from the caps of R2 at all its samples (its layout)
 * and the vectors v_s, a_s, omega_s, alpha_s (at[0..3]) at the grid and just left of the
 * interior breakpoints (the samples' first rows) and at the middle of every stage (middle[0..3],
 * N rows). Writes xcap, ycap (N,), ellipses (E, 4, width) and binding (E, width) of stages
 * 0..N-1; factor (N,) and ends (N,) are its room.
 */
static void set_up(Py_ssize_t n, Py_ssize_t per, const double *inside, Py_ssize_t fractions,
                   const double *caps, const Rows *at, const Rows *middle, const double *step,
                   const double *limits, double tiny, Py_ssize_t width, double *xcap,
                   double *ycap, double *ellipses, double *binding, double *factor,
                   Py_ssize_t *ends)
{
    Py_ssize_t first = n + n / per, count = ellipse_count(limits);
    /* The sample of every stage's end: from its left at an interior breakpoint. */
    for (Py_ssize_t i = 0, j = 0; i < n; i++)
        ends[i] = i + 1 == (j + 1) * per && i + 1 < n ? n + ++j : i + 1;
    /* The chord of a stage's end caps kept below its caps inside. */
    for (Py_ssize_t i = 0; i < n; i++) {
        double start_cap = caps[i], end_cap = caps[ends[i]], low = NAN;
        for (Py_ssize_t k = 0; k < fractions; k++) {
            double f = inside[k];
            low = least_number(low, caps[first + k * n + i] /
                                    ((1.0 - f) * start_cap + f * end_cap));
        }
        factor[i] = isfinite(start_cap) && isfinite(end_cap) ? least(1.0, low) : 1.0;
        xcap[i] = start_cap;
        ycap[i] = end_cap;
    }
    /* Both stages of a grid point lowered alike, then the point's cap the smaller of both. */
    for (Py_ssize_t i = 0; i < n; i++) {
        xcap[i] *= least(factor[i], i > 0 ? factor[i - 1] : 1.0);
        ycap[i] *= least(i + 1 < n ? factor[i + 1] : 1.0, factor[i]);
    }
    double before = INFINITY;
    for (Py_ssize_t i = 0; i < n; i++) {
        double x = least(xcap[i], before), y = least(i + 1 < n ? xcap[i + 1] : INFINITY,
                                                         ycap[i]);
        before = ycap[i];
        xcap[i] = x;
        ycap[i] = y;
    }
    /* R4 at fractions 0, 0.5 and 1 of every stage, then the strips' caps. */
    static const double AT[3] = {0.0, 0.5, 1.0};
    Py_ssize_t k = 0;
    for (int which = 0; which < 2; which++) {
        double bound = limits[3 + which];
        if (!(bound > 0.0))
            continue;
        double scale = 1.0 / bound;
        int one = which == 0 ? 2 : 0, other = which == 0 ? 3 : 1;
        for (int j = 0; j < 3; j++, k++)
            for (Py_ssize_t i = 0; i < n; i++) {
                const Rows *rows = j == 1 ? middle : at;
                Py_ssize_t row = j == 0 ? i : j == 1 ? i : ends[i];
                double u[3], w[3], e[4];
                vector_at(&rows[one], row, u);
                vector_at(&rows[other], row, w);
                cone(u, w, 0.5 / step[i], scale, AT[j], e);
                for (int field = 0; field < 4; field++)
                    ellipses[(4 * k + field) * width + i] = e[field];
            }
    }
    for (Py_ssize_t i = 0; i < n; i++)
        for (k = 0; k < count; k++) {
            double xx = ellipses[4 * k * width + i], yy = ellipses[(4 * k + 2) * width + i];
            if (yy <= tiny)
                xcap[i] = least(xcap[i], 1.0 / sqrt(xx));
            if (xx <= tiny)
                ycap[i] = least(ycap[i], 1.0 / sqrt(yy));
        }
    for (k = 0; k < count; k++)
        for (Py_ssize_t i = 0; i < n; i++) {
            double xx = ellipses[4 * k * width + i], xy = ellipses[(4 * k + 1) * width + i],
                   yy = ellipses[(4 * k + 2) * width + i], x = xcap[i], y = ycap[i];
            binding[k * width + i] = xx * x * x > 1.0 || yy * y * y > 1.0 ||
                                     xx * x * x + 2.0 * xy * x * y + yy * y * y > 1.0;
        }
}

/*
 * stage_set_up(v_s, a_s, omega_s, alpha_s (M, 3) each, step (N,), inside (F,), per, middle,
 *              limits (5,), tiny, xcap (N,), ycap (N,), ellipses (E, 4, N), binding (E, N))
 *
 * kernels.py's stage_set_up: the samples are the path's at the grid (N + 1), just left of
 * every interior breakpoint (every per-th grid point), then at the fractions inside (F N,
 * fraction-major); limits are W, V, r, A, L (kept; 0: none); inside[middle] is 0.5. Writes
 * the velocity caps of R2 (lowered for the samples inside), the ellipses of R4 at fractions
 * 0, 0.5, 1 of every stage (angular, then linear, for each acceleration limit given), the
 * caps of their strips and whether each cuts its stage's box (1.0) or not (0.0).
 */
static PyObject *stage_set_up(PyObject *self, PyObject *args)
{
    PyObject *vector_objects[4], *objects[7];
    Vectors samples[4];
    Array a[7];
    Py_ssize_t per, middle;
    double tiny;
    if (!PyArg_ParseTuple(args, "OOOOOOnnOdOOOO", &vector_objects[0], &vector_objects[1],
                          &vector_objects[2], &vector_objects[3], &objects[0], &objects[1],
                          &per, &middle, &objects[2], &tiny, &objects[3], &objects[4],
                          &objects[5], &objects[6]))
        return NULL;
    if (take_vectors(vector_objects, samples, 4) < 0)
        return NULL;
    if (take_all(objects, a, 7, 3) < 0) {
        release_vectors(samples, 4);
        return NULL;
    }
    const double *step = a[0].data, *inside = a[1].data, *limits = a[2].data;
    Py_ssize_t n = a[0].size, fractions = a[1].size, inner = per > 0 ? n / per - 1 : -1;
    Py_ssize_t first = n + 1 + inner, rows = first + fractions * n;
    Py_ssize_t count = a[2].size == 5 ? ellipse_count(limits) : 0;
    int sizes = a[2].size == 5 && n > 0 && per > 0 && n % per == 0 && middle >= 0 &&
                middle < fractions && inside[middle] == 0.5 && a[3].size == n &&
                a[4].size == n && a[5].size == 4 * count * n && a[6].size == count * n;
    for (int k = 0; k < 4; k++)
        sizes = sizes && samples[k].rows == rows;
    if (!sizes) {
        release_vectors(samples, 4);
        return size_error(a, 7, "stage_set_up: sizes do not match");
    }
    double *factor = PyMem_Malloc(sizeof(double) * (size_t)(n + rows)), *caps = factor + n;
    Py_ssize_t *ends = PyMem_Malloc(sizeof(Py_ssize_t) * (size_t)n);
    if (factor == NULL || ends == NULL) {
        PyMem_Free(factor);
        PyMem_Free(ends);
        release_vectors(samples, 4);
        release(a, 7);
        return PyErr_NoMemory();
    }
    Rows at[4], middles[4];
    for (int k = 0; k < 4; k++) {
        Py_buffer *view = &samples[k].view;
        at[k] = (Rows){(const char *)view->buf, view->strides[0], view->strides[1]};
        middles[k] = at[k];
        middles[k].base += (first + middle * n) * view->strides[0];
    }
    for (Py_ssize_t row = 0; row < rows; row++) {      /* R2 at every sample */
        double v[3], omega[3];
        vector_at(&at[0], row, v);
        vector_at(&at[2], row, omega);
        caps[row] = velocity_cap(v, omega, limits);
    }
    set_up(n, per, inside, fractions, caps, at, middles, step, limits, tiny, n, a[3].data,
           a[4].data, a[5].data, a[6].data, factor, ends);
    PyMem_Free(factor);
    PyMem_Free(ends);
    release_vectors(samples, 4);
    release(a, 7);
    Py_RETURN_NONE;
}

/*
 * min(value, p at + sqrt(q - r at^2)) over stage i's binding ellipses (R5 of retime.py), with
 * (p, q, r) = (-xy, 1, det / scale) / scale and scale = xx, or yy when exchange (kernels.py's
 * _rows); an ellipse that does not bind the stage, or is flat in that direction, bounds nothing.
 */
static double smallest_bound(const double *ellipses, const double *binding, Py_ssize_t count,
                             Py_ssize_t n, Py_ssize_t i, int exchange, double tiny, double at,
                             double value)
{
    for (Py_ssize_t k = 0; k < count; k++) {
        const double *e = ellipses + 4 * k * n;
        double scale = exchange ? e[2 * n + i] : e[i];
        if (binding[k * n + i] == 0.0 || !(scale > tiny))
            continue;
        double p = -e[n + i] / scale, q = 1.0 / scale, r = e[3 * n + i] / (scale * scale);
        double room = q - r * at * at;
        double bound = p * at + (room > 0.0 ? sqrt(room) : 0.0);
        if (bound < value)
            value = bound;
    }
    return value;
}

/* The backward pass of backward over N stages (E ellipses) into beta (N + 1,). */
static void backward_pass(const double *tops_x, const double *tops_y, const double *caps,
                          const double *ellipses, const double *binding, Py_ssize_t count,
                          Py_ssize_t n, double end, double tiny, double *beta)
{
    double b = end;
    beta[n] = b;
    for (Py_ssize_t i = n - 1; i >= 0; i--) {
        if (b >= tops_y[i])
            b = tops_x[i];
        else
            b = smallest_bound(ellipses, binding, count, n, i, 0, tiny, b, caps[i]);
        beta[i] = b;
    }
}

/*
 * backward(top_x (N,), top_y (N,), xcap (N,), ellipses (E, 4, N), binding (E, N), end, tiny,
 *          beta (N + 1,))
 *
 * kernels.py's backward (retime.py): the controllable set's upper ends from beta_N = end.
 */
static PyObject *backward(PyObject *self, PyObject *args)
{
    PyObject *objects[6];
    Array a[6];
    double end, tiny;
    if (!PyArg_ParseTuple(args, "OOOOOddO", &objects[0], &objects[1], &objects[2], &objects[3],
                          &objects[4], &end, &tiny, &objects[5]))
        return NULL;
    if (take_all(objects, a, 6, 5) < 0)
        return NULL;
    Py_ssize_t n = a[0].size, count = n > 0 ? a[4].size / n : 0;
    if (a[1].size != n || a[2].size != n || a[3].size != 4 * count * n ||
            a[4].size != count * n || a[5].size != n + 1)
        return size_error(a, 6, "backward: sizes do not match");
    backward_pass(a[0].data, a[1].data, a[2].data, a[3].data, a[4].data, count, n, end, tiny,
                  a[5].data);
    release(a, 6);
    Py_RETURN_NONE;
}

/*
 * forward(start, beta (N + 1,), ycap (N,), ellipses (E, 4, N), binding (E, N), tiny,
 *         grid (N + 1,), rate (N + 1,), times (N + 1,), change (N,)) -> stop
 *
 * kernels.py's forward (retime.py): the fastest profile x from x_0 = start, below beta, as
 * kernels.py's profile takes it: sdot = sqrt(x) at the grid points, when each is reached (2 d /
 * (sdot_i + sdot_i+1) a stage, summed in turn) and sddot on every stage; stop is the first
 * stage with no speed at either end, -1 if none.
 */
static PyObject *forward(PyObject *self, PyObject *args)
{
    PyObject *objects[8];
    Array a[8];
    double start, tiny;
    if (!PyArg_ParseTuple(args, "dOOOOdOOOO", &start, &objects[0], &objects[1], &objects[2],
                          &objects[3], &tiny, &objects[4], &objects[5], &objects[6],
                          &objects[7]))
        return NULL;
    if (take_all(objects, a, 8, 5) < 0)
        return NULL;
    Py_ssize_t n = a[1].size, count = n > 0 ? a[3].size / n : 0;
    if (a[0].size != n + 1 || a[2].size != 4 * count * n || a[3].size != count * n ||
            a[4].size != n + 1 || a[5].size != n + 1 || a[6].size != n + 1 || a[7].size != n)
        return size_error(a, 8, "forward: sizes do not match");
    const double *beta = a[0].data, *caps = a[1].data, *grid = a[4].data;
    double *rate = a[5].data, *times = a[6].data, *change = a[7].data, value = start;
    rate[0] = sqrt(value);
    for (Py_ssize_t i = 0; i < n; i++) {
        double cap = caps[i] < beta[i + 1] ? caps[i] : beta[i + 1];   /* Python min() */
        double reach = smallest_bound(a[2].data, a[3].data, count, n, i, 1, tiny, value, cap);
        value = reach > 0.0 ? reach : 0.0;
        rate[i + 1] = sqrt(value);
    }
    Py_ssize_t stop = -1;
    times[0] = 0.0;
    for (Py_ssize_t i = 0; i < n; i++) {
        double total = rate[i] + rate[i + 1];
        if (!(total > 0.0) && stop < 0)
            stop = i;
        double dt = 2.0 * (grid[i + 1] - grid[i]) / total;
        times[i + 1] = times[i] + dt;
        change[i] = (rate[i + 1] - rate[i]) / dt;
    }
    release(a, 8);
    return PyLong_FromSsize_t(stop);
}

/* x_hi of R5 at y = other (sign -1: x_lo), as kernels.py's _root. */
static double root_at(double xx, double xy, double det, double other, double sign)
{
    return (-xy * other + sign * sqrt(xx - det * other * other)) / xx;
}

/* The best candidate of a stage so far: its x (-1: none feasible yet) and y. */
typedef struct {
    const double *e;            /* the stage's ellipses: field f of ellipse k at e[(4k + f) n] */
    Py_ssize_t n, count;
    double xcap, ycap, above, slack, x, y;
} Top;

/* Whether (x, y) is in the box and every ellipse, both within the slack. */
static int feasible(const Top *top, double x, double y)
{
    int ok = isfinite(x) && isfinite(y) && x <= top->xcap * top->above &&
             y >= -top->slack * top->ycap && y <= top->ycap * top->above;
    for (Py_ssize_t k = 0; k < top->count && ok; k++) {
        const double *e = top->e + 4 * k * top->n;
        ok = e[0] * x * x + 2.0 * e[top->n] * x * y + e[2 * top->n] * y * y <= top->above;
    }
    return ok;
}

/* Offer the candidate (x, y): kept when feasible and of larger x than the best so far. */
static void offer(Top *top, double x, double y)
{
    if (x > top->x && feasible(top, x, y)) {
        top->x = x;
        top->y = y;
    }
}

/*
 * The tops of stage_tops of stages 0..n-1 of E = count ellipses (E, 4, width) and binding
 * (E, width).
 */
static void tops(const double *ellipses, const double *binding, Py_ssize_t count,
                 Py_ssize_t width, Py_ssize_t n, const double *xcap, const double *ycap,
                 double slack, double *top_x, double *top_y)
{
    for (Py_ssize_t i = 0; i < n; i++) {
        Top top = {ellipses + i, width, count, xcap[i], ycap[i], 1.0 + slack, slack, -1.0, 0.0};
        int cuts = 0;
        for (Py_ssize_t k = 0; k < count; k++)
            cuts = cuts || binding[k * width + i] != 0.0;
        if (!cuts) {
            top_x[i] = xcap[i];
            top_y[i] = 0.0;
            continue;
        }
        offer(&top, top.xcap, 0.0);
        offer(&top, top.xcap, top.ycap);
        /* A corner at x = xcap is feasible: what lies further right does only within the slack */
        Py_ssize_t others = top.x >= top.xcap ? 0 : count;
#define E(k, field) top.e[(4 * (k) + (field)) * width]
        for (Py_ssize_t k = 0; k < others; k++) {
            if (binding[k * width + i] == 0.0)
                continue;
            double xx = E(k, 0), xy = E(k, 1), yy = E(k, 2), det = E(k, 3), x;
            if ((x = sqrt(yy / det)) > top.x)
                offer(&top, x, -xy / sqrt(yy * det));
            offer(&top, 1.0 / sqrt(xx), 0.0);
            offer(&top, root_at(xx, xy, det, top.ycap, 1.0), top.ycap);
            if (top.xcap > top.x) {
                offer(&top, top.xcap, root_at(yy, xy, det, top.xcap, 1.0));
                offer(&top, top.xcap, root_at(yy, xy, det, top.xcap, -1.0));
            }
        }
        for (Py_ssize_t k = 0; k < others; k++)
            for (Py_ssize_t l = k + 1; l < others; l++) {
                if (binding[k * width + i] == 0.0 || binding[l * width + i] == 0.0)
                    continue;
                /* Both boundaries: (M_k - M_l) is zero along y = t x (a quadratic in t). */
                double xx = E(k, 0), xy = E(k, 1), yy = E(k, 2);
                double dxx = xx - E(l, 0), dxy = xy - E(l, 1), dyy = yy - E(l, 2);
                double discriminant = dxy * dxy - dxx * dyy;
                if (!(discriminant >= 0.0))         /* no real root: both NaN */
                    continue;
                double q = -(dxy + copysign(sqrt(discriminant), dxy));
                double slopes[2] = {q / dyy, dxx / q};
                for (int j = 0; j < 2; j++) {
                    double t = slopes[j], x = 1.0 / sqrt(xx + 2.0 * xy * t + yy * t * t);
                    if (x > top.x)
                        offer(&top, x, t * x);
                }
            }
#undef E
        double bx = top.x > 0.0 ? top.x : 0.0, by = top.y;      /* np.clip */
        top_x[i] = bx < xcap[i] ? bx : xcap[i];
        by = by > 0.0 ? by : 0.0;
        top_y[i] = by < ycap[i] ? by : ycap[i];
    }
}

/*
 * stage_tops(ellipses (E, 4, N), binding (E, N), xcap (N,), ycap (N,), top_x (N,), top_y (N,),
 *            slack)
 *
 * kernels.py's stage_tops (retime.py): per stage that an ellipse binds, the candidates for the
 * largest x of the binding ellipses' intersection with the box, tested against all ellipses,
 * the first best kept; (xcap, 0) where none binds. A candidate's y is computed only when its x
 * can win, since an earlier candidate wins a tie.
 */
static PyObject *stage_tops(PyObject *self, PyObject *args)
{
    PyObject *objects[6];
    Array a[6];
    double slack;
    if (!PyArg_ParseTuple(args, "OOOOOOd", &objects[0], &objects[1], &objects[2], &objects[3],
                          &objects[4], &objects[5], &slack))
        return NULL;
    if (take_all(objects, a, 6, 4) < 0)
        return NULL;
    Py_ssize_t n = a[2].size, count = n > 0 ? a[1].size / n : 0;
    if (a[0].size != 4 * count * n || a[1].size != count * n || a[3].size != n ||
            a[4].size != n || a[5].size != n)
        return size_error(a, 6, "stage_tops: sizes do not match");
    tops(a[0].data, a[1].data, count, n, n, a[2].data, a[3].data, slack, a[4].data, a[5].data);
    release(a, 6);
    Py_RETURN_NONE;
}

/*
 * spline_stages(knots (K,), columns (4, 7, K - 1), grid (C + 1,), per, inside (F,), middle,
 *               limits (a tuple of 5), tiny, slack, previous, xcap (N,), ycap (N,),
 *               ellipses (E, 4, N), binding (E, N), top_x (N,), top_y (N,), beta (N + 1,))
 *
 * kernels.py's spline_stages: stage_set_up, stage_tops and backward (from beta_N = ycap[N - 1])
 * of the path of a pose spline (pose's columns and knots; the path's parameter is its clock),
 * sampled here where kernels.py's sample_times puts the samples (spline_at, angular), on the
 * C stages of grid. Either C = N and previous None, or C < N and previous the (xcap, ycap,
 * ellipses, binding, top_x, top_y) of the N stages of a path that is this one from stage
 * C - 2 on: those stages are previous's.
 */
static PyObject *spline_stages(PyObject *self, PyObject *args)
{
    PyObject *objects[11], *previous, *old_objects[6];
    Array a[11], old[6];
    Py_ssize_t per, middle;
    double limits[5], tiny, slack;
    if (!PyArg_ParseTuple(args, "OOOnOn(ddddd)ddOOOOOOOO", &objects[0], &objects[1],
                          &objects[2], &per, &objects[3], &middle, &limits[0], &limits[1],
                          &limits[2], &limits[3], &limits[4], &tiny, &slack, &previous,
                          &objects[4], &objects[5], &objects[6], &objects[7], &objects[8],
                          &objects[9], &objects[10]))
        return NULL;
    int reuse = previous != Py_None;
    if (reuse && !(PyTuple_Check(previous) && PyTuple_GET_SIZE(previous) == 6)) {
        PyErr_SetString(PyExc_TypeError, "spline_stages: previous must be None or 6 arrays");
        return NULL;
    }
    if (take_all(objects, a, 11, 4) < 0)
        return NULL;
    for (int k = 0; k < 6; k++)
        old_objects[k] = reuse ? PyTuple_GET_ITEM(previous, k) : Py_None;
    if (reuse && take_all(old_objects, old, 6, 6) < 0) {
        release(a, 11);
        return NULL;
    }
    const double *knots = a[0].data, *columns = a[1].data, *grid = a[2].data;
    const double *inside = a[3].data;
    double *xcap = a[4].data, *ycap = a[5].data, *ellipses = a[6].data, *binding = a[7].data;
    double *top_x = a[8].data, *top_y = a[9].data;
    Py_ssize_t knot_count = a[0].size, c = a[2].size - 1, fractions = a[3].size;
    Py_ssize_t n = a[4].size, first = per > 0 ? c + c / per : 0, rows = first + fractions * c;
    Py_ssize_t count = ellipse_count(limits);
    Py_ssize_t sizes[6] = {n, n, 4 * count * n, count * n, n, n};
    int fits = knot_count >= 2 && a[1].size == 28 * (knot_count - 1) && c > 0 && per > 0 &&
               c % per == 0 && middle >= 0 && middle < fractions && inside[middle] == 0.5 &&
               (reuse ? 2 < c && c < n : c == n) && a[10].size == n + 1;
    for (int k = 0; k < 6; k++)
        fits = fits && a[4 + k].size == sizes[k] && (!reuse || old[k].size == sizes[k]);
    if (!fits) {
        if (reuse)
            release(old, 6);
        return size_error(a, 11, "spline_stages: sizes do not match");
    }
    /* Room: the caps of every sample, v_s, a_s, omega_s, alpha_s at the first rows and the
     * middles, the steps and the factors. */
    double *caps = PyMem_Malloc(sizeof(double) * (size_t)(rows + 12 * (first + c) + 2 * c));
    Py_ssize_t *ends = PyMem_Malloc(sizeof(Py_ssize_t) * (size_t)c);
    if (caps == NULL || ends == NULL) {
        PyMem_Free(caps);
        PyMem_Free(ends);
        if (reuse)
            release(old, 6);
        release(a, 11);
        return PyErr_NoMemory();
    }
    double *table = caps + rows, *middles = table + 12 * first, *step = middles + 12 * c;
    double *factor = step + c;
    Rows at[4], middle_rows[4];
    for (int k = 0; k < 4; k++) {
        at[k] = (Rows){(const char *)(table + 3 * k), 12 * sizeof(double), sizeof(double)};
        middle_rows[k] = (Rows){(const char *)(middles + 3 * k), 12 * sizeof(double),
                                sizeof(double)};
    }
    for (Py_ssize_t i = 0; i < c; i++)
        step[i] = grid[i + 1] - grid[i];
    Py_ssize_t segment = 0;
    for (Py_ssize_t row = 0; row < rows; row++) {
        double s, value[7], rate[7], second[7], omega[3], alpha[3];
        Py_ssize_t k = (row - first) / c, i = (row - first) % c;
        if (row <= c)
            s = grid[row];
        else if (row < first)
            s = nextafter(grid[(row - c) * per], -INFINITY);
        else
            s = grid[i] + inside[k] * step[i];
        double *out = row < first ? table + 12 * row : k == middle ? middles + 12 * i : NULL;
        /* a_s and alpha_s only where the ellipses take them */
        spline_at(knots, knot_count, columns, s, out != NULL, &segment, value, rate, second);
        angular(value + 3, rate + 3, second + 3, omega, out != NULL ? alpha : NULL);
        caps[row] = velocity_cap(rate, omega, limits);
        if (out != NULL)
            for (int j = 0; j < 3; j++) {
                out[j] = rate[j];
                out[3 + j] = second[j];
                out[6 + j] = omega[j];
                out[9 + j] = alpha[j];
            }
    }
    set_up(c, per, inside, fractions, caps, at, middle_rows, step, limits, tiny, n, xcap, ycap,
           ellipses, binding, factor, ends);
    PyMem_Free(caps);
    PyMem_Free(ends);
    Py_ssize_t kept = reuse ? c - 2 : n;
    tops(ellipses, binding, count, n, kept, xcap, ycap, slack, top_x, top_y);
    if (reuse) {
        double *into[6] = {xcap, ycap, ellipses, binding, top_x, top_y};
        for (int k = 0; k < 6; k++) {
            Py_ssize_t rows_of = k == 2 ? 4 * count : k == 3 ? count : 1;
            for (Py_ssize_t r = 0; r < rows_of; r++)
                memcpy(into[k] + r * n + kept, old[k].data + r * n + kept,
                       sizeof(double) * (size_t)(n - kept));
        }
        release(old, 6);
    }
    backward_pass(top_x, top_y, xcap, ellipses, binding, count, n, ycap[n - 1], tiny,
                  a[10].data);
    release(a, 11);
    Py_RETURN_NONE;
}


/* NaN-propagating maximum, as np.maximum. */
static double most(double a, double b)
{
    return isnan(a) ? a : isnan(b) ? b : a > b ? a : b;
}

/* The Array sizes of a PathTiming: grid, rate, times (N + 1,) and change (N,). */
static int timing_sizes(const Array *timing)
{
    Py_ssize_t n = timing[3].size;
    return n > 0 && timing[0].size == n + 1 && timing[1].size == n + 1 && timing[2].size == n + 1;
}

/*
 * s, sdot, sddot at time t of a timing (grid, rate, times (N + 1,), change (N,)), as kernels.py's
 * timing_at: before 0 the start and after times[N] the end, at rest.
 */
static void timing_at(const double *grid, const double *rate, const double *times,
                      const double *change, Py_ssize_t n, double t, double *out)
{
    double end = times[n], clamped = least(most(t, 0.0), end);
    /* searchsorted(times, clamped, side='right') - 1, at most n - 1 (NaN: n - 1) */
    Py_ssize_t low = right_of(times, n + 1, clamped), i = low - 1 < n - 1 ? low - 1 : n - 1;
    double tau = clamped - times[i], r = rate[i], c = change[i];
    int inside = t >= 0.0 && t <= end;
    out[0] = clamped >= end ? grid[n] : least(grid[i] + tau * (r + 0.5 * c * tau), grid[i + 1]);
    out[1] = inside ? r + c * tau : 0.0;
    out[2] = inside ? c : 0.0;
}

/*
 * timed_pose(knots (K,), columns (4, 7, K - 1), grid, rate, times (N + 1,), change (N,), t (m,),
 *            rows (m, 19))
 *
 * kernels.py's timed_rows: the pose spline on the timing s(t) (its clock is s), rows as pose's
 * with the chain rule R1 of retime.py: v sdot, omega sdot, v sddot + a sdot^2, omega sddot +
 * alpha sdot^2.
 */
static PyObject *timed_pose(PyObject *self, PyObject *args)
{
    PyObject *objects[8];
    Array a[8];
    if (!PyArg_ParseTuple(args, "OOOOOOOO", &objects[0], &objects[1], &objects[2], &objects[3],
                          &objects[4], &objects[5], &objects[6], &objects[7]))
        return NULL;
    if (take_all(objects, a, 8, 7) < 0)
        return NULL;
    Py_ssize_t knot_count = a[0].size, n = a[5].size, samples = a[6].size;
    if (knot_count < 2 || a[1].size != 28 * (knot_count - 1) || !timing_sizes(a + 2) ||
            a[7].size != 19 * samples)
        return size_error(a, 8, "timed_pose: sizes do not match");
    const double *knots = a[0].data, *columns = a[1].data, *t = a[6].data;
    Py_ssize_t segment = 0;
    for (Py_ssize_t r = 0; r < samples; r++) {
        double at[3], *row = a[7].data + 19 * r;
        timing_at(a[2].data, a[3].data, a[4].data, a[5].data, n, t[r], at);
        pose_row(knots, knot_count, columns, at[0], &segment, row);
        double squared = at[1] * at[1];
        for (int c = 0; c < 3; c++) {       /* the chain rule: d/dt = sdot d/ds */
            row[13 + c] = row[7 + c] * at[2] + row[13 + c] * squared;
            row[16 + c] = row[10 + c] * at[2] + row[16 + c] * squared;
            row[7 + c] *= at[1];
            row[10 + c] *= at[1];
        }
    }
    release(a, 8);
    Py_RETURN_NONE;
}

/*
 * time_at(grid, rate, times (N + 1,), change (N,), s (m,), out (m,))
 *
 * kernels.py's time_at: when a timing reaches s, from ds = sdot tau + sddot tau^2 / 2 solved
 * without cancellation.
 */
static PyObject *time_at(PyObject *self, PyObject *args)
{
    PyObject *objects[6];
    Array a[6];
    if (!PyArg_ParseTuple(args, "OOOOOO", &objects[0], &objects[1], &objects[2], &objects[3],
                          &objects[4], &objects[5]))
        return NULL;
    if (take_all(objects, a, 6, 5) < 0)
        return NULL;
    Py_ssize_t n = a[3].size, m = a[4].size;
    if (!timing_sizes(a) || a[5].size != m)
        return size_error(a, 6, "time_at: sizes do not match");
    const double *grid = a[0].data, *rate = a[1].data, *times = a[2].data, *change = a[3].data;
    const double *s = a[4].data;
    double *out = a[5].data;
    for (Py_ssize_t r = 0; r < m; r++) {
        double at = s[r];
        /* clip(searchsorted(grid, s, side='right') - 1, 0, N - 1) (NaN: N - 1) */
        Py_ssize_t low = right_of(grid, n + 1, at);
        Py_ssize_t i = low - 1 > n - 1 ? n - 1 : low - 1 < 0 ? 0 : low - 1;
        double ds = at - grid[i], r0 = rate[i];
        double root = sqrt(most(r0 * r0 + 2.0 * change[i] * ds, 0.0));
        double tau = ds > 0.0 ? 2.0 * ds / (r0 + root) : 0.0;
        out[r] = at >= grid[n] ? times[n] : times[i] + tau;
    }
    release(a, 6);
    Py_RETURN_NONE;
}

/*
 * last_difference(a, b, columns) -> k
 *
 * kernels.py's last_difference: a and b of one size, as (size / columns, columns) rows; the last
 * column where they differ (NaN differs from everything), -1 if none.
 */
static PyObject *last_difference(PyObject *self, PyObject *args)
{
    PyObject *objects[2];
    Array a[2];
    Py_ssize_t columns;
    if (!PyArg_ParseTuple(args, "OOn", &objects[0], &objects[1], &columns))
        return NULL;
    if (take_all(objects, a, 2, 2) < 0)
        return NULL;
    if (a[0].size != a[1].size || columns <= 0 || a[0].size % columns != 0)
        return size_error(a, 2, "last_difference: sizes do not match");
    Py_ssize_t rows = a[0].size / columns, last = -1;
    for (Py_ssize_t k = columns - 1; k >= 0 && last < 0; k--)
        for (Py_ssize_t r = 0; r < rows; r++)
            if (a[0].data[r * columns + k] != a[1].data[r * columns + k]) {
                last = k;
                break;
            }
    release(a, 2);
    return PyLong_FromSsize_t(last);
}

/*
 * check_waypoints(times (n,), quats (n, 4), positions (n, 3) or None, max_time, min_step,
 *                 silent, max_coordinate, norms (n,), unit (n, 4)) -> bool
 *
 * waypoints.py's one-pass check of a request: every |t| <= max_time, every step >= min_step,
 * every quaternion norm within silent of 1, every |coordinate| <= max_coordinate (NaN fails
 * each). The norms (as np.linalg.norm: squares summed in order) and the quaternions divided by
 * them (unit) are written whatever the verdict.
 */
static int check_rows(Py_ssize_t n, const double *t, const double *q, const double *p,
                      double max_time, double min_step, double silent, double max_coordinate,
                      double *norms, double *unit)
{
    int ok = 1;
    for (Py_ssize_t k = 0; k < n; k++) {
        const double *row = q + 4 * k;
        double sum = row[0] * row[0];
        sum += row[1] * row[1];
        sum += row[2] * row[2];
        sum += row[3] * row[3];
        norms[k] = sqrt(sum);
        for (int c = 0; c < 4; c++)
            unit[4 * k + c] = row[c] / norms[k];
        if (!(fabs(t[k]) <= max_time) || (k > 0 && !(t[k] - t[k - 1] >= min_step)) ||
                !(fabs(norms[k] - 1.0) <= silent))
            ok = 0;
        if (p != NULL)
            for (int c = 0; c < 3; c++)
                if (!(fabs(p[3 * k + c]) <= max_coordinate))
                    ok = 0;
    }
    return ok;
}

static PyObject *check_waypoints(PyObject *self, PyObject *args)
{
    PyObject *objects[5], *positions;
    Array a[5];
    double max_time, min_step, silent, max_coordinate;
    if (!PyArg_ParseTuple(args, "OOOddddOO", &objects[0], &objects[1], &positions, &max_time,
                          &min_step, &silent, &max_coordinate, &objects[3], &objects[4]))
        return NULL;
    int with_positions = positions != Py_None;
    objects[2] = with_positions ? positions : objects[0];
    if (take_all(objects, a, 5, 3) < 0)
        return NULL;
    Py_ssize_t n = a[0].size;
    if (a[1].size != 4 * n || (with_positions && a[2].size != 3 * n) || a[3].size != n ||
            a[4].size != 4 * n)
        return size_error(a, 5, "check_waypoints: sizes do not match");
    int ok = check_rows(n, a[0].data, a[1].data, with_positions ? a[2].data : NULL, max_time,
                        min_step, silent, max_coordinate, a[3].data, a[4].data);
    release(a, 5);
    return PyBool_FromLong(ok);
}

/*
 * split_poses(rows (n, 7), positions (n, 3), quats (n, 4))
 *
 * Poses as messages give them, x y z qx qy qz qw, into positions and wxyz quaternions (the
 * readers of messages.py: a copy and a column reorder).
 */
static void split_rows(Py_ssize_t n, const double *rows, double *p, double *q)
{
    for (Py_ssize_t k = 0; k < n; k++, rows += 7, p += 3, q += 4) {
        p[0] = rows[0];
        p[1] = rows[1];
        p[2] = rows[2];
        q[0] = rows[6];
        q[1] = rows[3];
        q[2] = rows[4];
        q[3] = rows[5];
    }
}

static PyObject *split_poses(PyObject *self, PyObject *args)
{
    PyObject *objects[3];
    Array a[3];
    if (!PyArg_ParseTuple(args, "OOO", &objects[0], &objects[1], &objects[2]))
        return NULL;
    if (take_all(objects, a, 3, 1) < 0)
        return NULL;
    Py_ssize_t n = a[0].size / 7;
    if (a[0].size != 7 * n || a[1].size != 3 * n || a[2].size != 4 * n)
        return size_error(a, 3, "split_poses: sizes do not match");
    split_rows(n, a[0].data, a[1].data, a[2].data);
    release(a, 3);
    Py_RETURN_NONE;
}

/*
 * first_duplicate(positions (n, 3), quats (n, 4), times (n,) or None) -> k
 *
 * replan.py's check: the first waypoint k >= 1 equal to waypoint k - 1 in position and
 * orientation (and in time, given times), else 0.
 */
static Py_ssize_t duplicate_at(Py_ssize_t n, const double *p, const double *q, const double *t)
{
    for (Py_ssize_t k = 1; k < n; k++) {
        int same = t == NULL || t[k] == t[k - 1];
        for (int c = 0; c < 3 && same; c++)
            same = p[3 * k + c] == p[3 * k - 3 + c];
        for (int c = 0; c < 4 && same; c++)
            same = q[4 * k + c] == q[4 * k - 4 + c];
        if (same)
            return k;
    }
    return 0;
}

static PyObject *first_duplicate(PyObject *self, PyObject *args)
{
    PyObject *objects[3], *times;
    Array a[3];
    if (!PyArg_ParseTuple(args, "OOO", &objects[0], &objects[1], &times))
        return NULL;
    int with_times = times != Py_None;
    objects[2] = with_times ? times : objects[0];
    if (take_all(objects, a, 3, 3) < 0)
        return NULL;
    Py_ssize_t n = a[0].size / 3;
    if (a[0].size != 3 * n || a[1].size != 4 * n || (with_times && a[2].size != n))
        return size_error(a, 3, "first_duplicate: sizes do not match");
    Py_ssize_t found = duplicate_at(n, a[0].data, a[1].data, with_times ? a[2].data : NULL);
    release(a, 3);
    return PyLong_FromSsize_t(found);
}


/*
 * orientation.py's align_signs of n quaternions q (n, 4) into out: consecutive dots >= 0.
 * Returns the sign the last one was given (-1.0: flipped).
 */
static double align(Py_ssize_t n, const double *q, double *out)
{
    double sign = 1.0;
    for (Py_ssize_t k = 0; k < n; k++) {
        if (k > 0) {
            const double *here = q + 4 * k, *before = q + 4 * k - 4;
            double dot = here[0] * before[0] + here[1] * before[1] + here[2] * before[2] +
                         here[3] * before[3];
            if (dot < 0)
                sign = -sign;
        }
        for (int c = 0; c < 4; c++)
            out[4 * k + c] = k > 0 ? q[4 * k + c] * sign : q[c];
    }
    return sign;
}

/* align_signs(quats (n, 4), out (n, 4)): align into out. */
static PyObject *align_signs(PyObject *self, PyObject *args)
{
    PyObject *objects[2];
    Array a[2];
    if (!PyArg_ParseTuple(args, "OO", &objects[0], &objects[1]))
        return NULL;
    if (take_all(objects, a, 2, 1) < 0)
        return NULL;
    Py_ssize_t n = a[0].size / 4;
    if (a[0].size != 4 * n || a[1].size != 4 * n)
        return size_error(a, 2, "align_signs: sizes do not match");
    align(n, a[0].data, a[1].data);
    release(a, 2);
    Py_RETURN_NONE;
}

/*
 * pose_spline(times (n,), points (n, 3), quats (n, 4), shortest, start (7,), end (7,),
 *             min_squared, resolution, aligned (n, 4), columns (4, 7, n - 1), bounds (n - 1,),
 *             scale (n - 1,), suspects (n - 1,)) -> (info, count, lowest)
 *
 * The default plan's spline in one call (core/pose_spline.py): the quaternions sign-aligned
 * into aligned (if shortest, else copied), the 7-component spline of points and aligned
 * through times (solve_spline: info) and the norm bounds of its quaternion part (bound_norms:
 * count suspects, lowest: the least bound, NaN skipped; not computed when info is not 0). The
 * end slopes are v, then xi_dot of the quaternions as given: the end's xi_dot is negated where
 * its quaternion was flipped.
 */
static int solve_pose(Py_ssize_t n, const double *times, const double *points,
                      const double *quats, int shortest, const double *start,
                      const double *end_given, double min_squared, double resolution,
                      double *aligned, double *columns, double *bounds, double *scale,
                      double *suspects, Py_ssize_t *count, double *lowest)
{
    double sign = 1.0, end[7];
    if (shortest)
        sign = align(n, quats, aligned);
    else
        memcpy(aligned, quats, sizeof(double) * (size_t)(4 * n));
    for (int c = 0; c < 7; c++)
        end[c] = c >= 3 && sign < 0 ? -end_given[c] : end_given[c];
    double *y = PyMem_RawMalloc(sizeof(double) * (size_t)(7 * n));
    if (y == NULL)
        return -1;
    for (Py_ssize_t k = 0; k < n; k++) {
        for (int c = 0; c < 3; c++)
            y[c * n + k] = points[3 * k + c];
        for (int c = 0; c < 4; c++)
            y[(3 + c) * n + k] = aligned[4 * k + c];
    }
    int info = solve_spline(n, 7, times, y, start, end, columns);
    PyMem_RawFree(y);
    if (info == 0) {
        *count = bound_norms(n, 7, 3, times, columns, min_squared, resolution, bounds, scale,
                             suspects);
        for (Py_ssize_t k = 0; k < n - 1; k++)
            *lowest = fmin(*lowest, bounds[k]);         /* np.fmin.reduce: NaN skipped */
    }
    return info;
}

static PyObject *pose_spline(PyObject *self, PyObject *args)
{
    PyObject *objects[10];
    Array a[10];
    int shortest;
    double min_squared, resolution;
    if (!PyArg_ParseTuple(args, "OOOpOOddOOOOO", &objects[0], &objects[1], &objects[2],
                          &shortest, &objects[3], &objects[4], &min_squared, &resolution,
                          &objects[5], &objects[6], &objects[7], &objects[8], &objects[9]))
        return NULL;
    if (take_all(objects, a, 10, 5) < 0)
        return NULL;
    Py_ssize_t n = a[0].size, m = n - 1;
    if (n < 2 || a[1].size != 3 * n || a[2].size != 4 * n || a[3].size != 7 || a[4].size != 7
            || a[5].size != 4 * n || a[6].size != 28 * m || a[7].size != m || a[8].size != m
            || a[9].size != m)
        return size_error(a, 10, "pose_spline: sizes do not match");
    Py_ssize_t count = 0;
    double lowest = NAN;
    int info = solve_pose(n, a[0].data, a[1].data, a[2].data, shortest, a[3].data, a[4].data,
                          min_squared, resolution, a[5].data, a[6].data, a[7].data, a[8].data,
                          a[9].data, &count, &lowest);
    release(a, 10);
    if (info < 0)
        return PyErr_NoMemory();
    return Py_BuildValue("(ind)", info, count, lowest);
}

/* Of rows (m, 19) split at first: rows[:first] finite (returned), the peak |omega|^2 after. */
static int figure_values(const double *rows, Py_ssize_t m, Py_ssize_t first, double *peak)
{
    int finite = 1;
    for (Py_ssize_t k = 0; k < 19 * first && finite; k++)
        finite = isfinite(rows[k]);
    *peak = -INFINITY;
    for (Py_ssize_t r = first; r < m && !isnan(*peak); r++) {
        const double *w = rows + 19 * r + 10;
        double squared = w[0] * w[0];
        squared += w[1] * w[1];
        squared += w[2] * w[2];
        if (isnan(squared) || squared > *peak)
            *peak = squared;
    }
    return finite;
}

/* row_figures' result: (finite, peak) as a tuple */
static PyObject *figures(int finite, double peak)
{
    return Py_BuildValue("(Nd)", PyBool_FromLong(finite), peak);
}

/*
 * row_figures(rows (m, 19), first) -> (finite, peak)
 *
 * Of pose rows (p, q, v, omega, a, alpha): whether rows[:first] are all finite, and the largest
 * |omega|^2 of rows[first:] (w_x^2 + w_y^2 + w_z^2 in that order; NaN if one is NaN, -inf if
 * there are none), as kernels.py's numpy twin.
 */
static PyObject *row_figures(PyObject *self, PyObject *args)
{
    PyObject *object;
    Array a[1];
    Py_ssize_t first;
    if (!PyArg_ParseTuple(args, "On", &object, &first))
        return NULL;
    if (take_all(&object, a, 1, 1) < 0)
        return NULL;
    Py_ssize_t m = a[0].size / 19;
    if (a[0].size != 19 * m || first < 0 || first > m)
        return size_error(a, 1, "row_figures: sizes do not match");
    double peak;
    int finite = figure_values(a[0].data, m, first, &peak);
    PyObject *result = figures(finite, peak);
    release(a, 1);
    return result;
}

/* Keep the largest of value and *best, and its row at: NaN (the first one) once there is one,
 * as np.max and np.argmax. */
static void track(double value, Py_ssize_t row, double *best, Py_ssize_t *at)
{
    if (!isnan(*best) && (isnan(value) || value > *best)) {
        *best = value;
        *at = row;
    }
}

/*
 * row_peaks(rows (m, 19)) -> (omega, alpha, v, a, at)
 *
 * The largest |omega|, |alpha|, |v| and |a| of m >= 1 pose rows, each sqrt((x^2 + y^2) + z^2)
 * as np.linalg.norm(axis=1) sums it, and at, the first row of the largest |omega| (kernels.py's
 * numpy twin).
 */
static PyObject *row_peaks(PyObject *self, PyObject *args)
{
    PyObject *object;
    Array a[1];
    if (!PyArg_ParseTuple(args, "O", &object))
        return NULL;
    if (take_all(&object, a, 1, 1) < 0)
        return NULL;
    Py_ssize_t m = a[0].size / 19;
    if (a[0].size != 19 * m || m < 1)
        return size_error(a, 1, "row_peaks: sizes do not match");
    static const int parts[4] = {10, 16, 7, 13};        /* omega, alpha, v, a */
    double best[4] = {-INFINITY, -INFINITY, -INFINITY, -INFINITY};
    Py_ssize_t at[4] = {0, 0, 0, 0};
    Py_BEGIN_ALLOW_THREADS
    for (Py_ssize_t r = 0; r < m; r++) {
        const double *row = a[0].data + 19 * r;
        for (int k = 0; k < 4; k++) {
            const double *x = row + parts[k];
            track(sqrt((x[0] * x[0] + x[1] * x[1]) + x[2] * x[2]), r, &best[k], &at[k]);
        }
    }
    Py_END_ALLOW_THREADS
    release(a, 1);
    return Py_BuildValue("(ddddn)", best[0], best[1], best[2], best[3], at[0]);
}

/*
 * pose_block(times (n,), columns (4, 7, n - 1), knots, first_ns, period_ns, rows (m, 19))
 *     -> (finite, peak)
 *
 * A block of tick rows of the pose spline and its row_figures in one call (ros/plan.py): with
 * knots, rows[:n] at the knot times, then the ticks; tick k at (first_ns + k period_ns) / 1e9 s
 * (int64 ns converted, then divided, as numpy divides an int64 array by NS). finite: the knot
 * rows; peak: of the tick rows.
 */
static void block_rows(Py_ssize_t n, const double *times, const double *columns,
                       Py_ssize_t at_knots, long long first_ns, long long period_ns,
                       Py_ssize_t m, double *rows)
{
    Py_ssize_t segment = 0;
    for (Py_ssize_t r = 0; r < at_knots; r++)
        pose_row(times, n, columns, times[r], &segment, rows + 19 * r);
    segment = 0;
    for (Py_ssize_t r = at_knots; r < m; r++)
        pose_row(times, n, columns,
                 (double)(first_ns + (long long)(r - at_knots) * period_ns) / 1e9, &segment,
                 rows + 19 * r);
}

static PyObject *pose_block(PyObject *self, PyObject *args)
{
    PyObject *objects[3];
    Array a[3];
    int knots;
    long long first_ns, period_ns;
    if (!PyArg_ParseTuple(args, "OOpLLO", &objects[0], &objects[1], &knots, &first_ns,
                          &period_ns, &objects[2]))
        return NULL;
    if (take_all(objects, a, 3, 2) < 0)
        return NULL;
    Py_ssize_t n = a[0].size, m = a[2].size / 19, at_knots = knots ? n : 0;
    if (n < 2 || a[1].size != 28 * (n - 1) || a[2].size != 19 * m || m < at_knots)
        return size_error(a, 3, "pose_block: sizes do not match");
    double peak;
    int finite;
    Py_BEGIN_ALLOW_THREADS          /* held buffers only: the other thread may run meanwhile */
    block_rows(n, a[0].data, a[1].data, at_knots, first_ns, period_ns, m, a[2].data);
    finite = figure_values(a[2].data, m, at_knots, &peak);
    Py_END_ALLOW_THREADS
    PyObject *result = figures(finite, peak);
    release(a, 3);
    return result;
}

/* The machine stores float64 and int32 little-endian (the CDR the direct path reads). */
static int little_endian(void)
{
    const unsigned one = 1;
    return *(const unsigned char *)&one == 1;
}

/*
 * pose_array_header(data) -> (stamp_ns, frame_start, frame_length, count, offset) or None
 *
 * A geometry_msgs/PoseArray's plain little-endian CDR bytes read as messages._Cdr reads them:
 * the header stamp, ns; where its frame_id's bytes are (start, length: the text without its
 * NUL, not decoded); the pose count; the byte offset where its poses (7 float64 each) start,
 * whether or not the bytes hold them. None for another encapsulation, bytes that end before
 * the count, or a machine of the other byte order.
 */
static PyObject *pose_array_header(PyObject *self, PyObject *args)
{
    Py_buffer data;
    if (!PyArg_ParseTuple(args, "y*", &data))
        return NULL;
    const unsigned char *bytes = data.buf;
    Py_ssize_t size = data.len, at = 16;
    int32_t sec;
    uint32_t nanosec, length, count;
    PyObject *result = NULL;
    if (!little_endian() || size < 16 || bytes[0] != 0 || bytes[1] != 1)
        goto none;
    memcpy(&sec, bytes + 4, 4);
    memcpy(&nanosec, bytes + 8, 4);
    memcpy(&length, bytes + 12, 4);
    if ((size_t)length > (size_t)(size - at))
        goto none;
    Py_ssize_t text = length > 0 ? (Py_ssize_t)length - 1 : 0;
    at += (Py_ssize_t)length;
    at += (4 - (at - 4) % 4) % 4;
    if (at + 4 > size)
        goto none;
    memcpy(&count, bytes + at, 4);
    at += 4;
    if (count > 0)
        at += (8 - (at - 4) % 8) % 8;
    result = Py_BuildValue("(Lnnnn)", (long long)sec * 1000000000LL + (long long)nanosec,
                           (Py_ssize_t)16, text, (Py_ssize_t)count, at);
    PyBuffer_Release(&data);
    return result;
none:
    PyBuffer_Release(&data);
    Py_RETURN_NONE;
}

/* xi_dot = E(xi)^T omega / 2 (eq. 10) of q (4,) wxyz and omega (3,), as pose_spline.py's. */
static void rate_from_omega(const double *q, const double *w, double *out)
{
    out[0] = -0.5 * (q[1] * w[0] + q[2] * w[1] + q[3] * w[2]);
    out[1] = 0.5 * (q[0] * w[0] - (q[2] * w[2] - q[3] * w[1]));
    out[2] = 0.5 * (q[0] * w[1] - (q[3] * w[0] - q[1] * w[2]));
    out[3] = 0.5 * (q[0] * w[2] - (q[1] * w[1] - q[2] * w[0]));
}

/* A tuple of the first count values (whole numbers held as doubles) as ints; NULL: error. */
static PyObject *index_tuple(const double *values, Py_ssize_t count)
{
    PyObject *tuple = PyTuple_New(count);
    for (Py_ssize_t k = 0; tuple != NULL && k < count; k++) {
        PyObject *index = PyLong_FromSsize_t((Py_ssize_t)values[k]);
        if (index == NULL)
            Py_CLEAR(tuple);
        else
            PyTuple_SET_ITEM(tuple, k, index);
    }
    return tuple;
}

enum { PLANNED, REFUSED, STATE_NOT_FINITE, SINGULAR, NOT_FINITE_AT_KNOTS };

/*
 * pose_plan(data, offset, n, step, lead, state (19,) or None, max_time, min_step, silent,
 *           max_coordinate, shortest, min_squared, resolution, first_ns, period_ns, m, block)
 *     -> (status, lowest, peak, duration, suspects, position, orientation)
 *
 * block: one float64 array holding, in this order, slopes (14,), times (N,), points (N, 3),
 * aligned (N, 4), columns (4, 7, N - 1), bounds (N - 1,), scale (N - 1,), start (13,) and
 * rows (N + m, 19) (kernels.PlanBuffers: one buffer to take, not nine).
 *
 * The default plan of a PoseArray in one call (ros/direct.py), as replan.plan_input and the
 * first block of ros/plan.py make it: the n poses at byte offset of data (pose_array_header)
 * split (split_rows), waypoint k at t = k step, the request's checks (duplicate_at,
 * check_rows), waypoint 0 (position, unit quaternion: the last two results), the knots (times,
 * points; their unit quaternions, aligned as solve_pose aligns them): with state (a
 * sample row p, q, v, omega, ...) and lead NaN the state's pose in place of waypoint 0, with
 * lead given before it at t = 0 (N = n + 1, waypoints at lead + k step); the state's p, v, q,
 * omega in start (left as it is without one); the start slopes from the state (else zero), the
 * end's zero (slopes: start, end); the spline (solve_pose: lowest, and the suspects' segment
 * indexes, a tuple) and the knot rows and m tick rows after them (block_rows) with their peak
 * |omega|^2; duration: the last knot's time. status: PLANNED, or why the caller plans it the
 * general way (which names what is wrong): REFUSED (a check), STATE_NOT_FINITE, SINGULAR, NOT_FINITE_AT_KNOTS. Rows is the
 * scratch until block_rows fills it (it holds 19 (N + m) doubles, more than the 6 n + 5 N
 * needed). Between the bytes' poses and the rows' figures it runs without the GIL.
 */
static PyObject *pose_plan(PyObject *self, PyObject *args)
{
    PyObject *block_object, *state_object;
    Array block, state = {0};
    Py_buffer data;
    Py_ssize_t offset, n, m;
    double step, lead, max_time, min_step, silent, max_coordinate, min_squared, resolution;
    int shortest;
    long long first_ns, period_ns;
    if (!PyArg_ParseTuple(args, "y*nnddOddddpddLLnO", &data, &offset, &n, &step, &lead,
                          &state_object, &max_time, &min_step, &silent, &max_coordinate,
                          &shortest, &min_squared, &resolution, &first_ns, &period_ns, &m,
                          &block_object))
        return NULL;
    int with_state = state_object != Py_None, before = !isnan(lead);
    if (!little_endian() || (before && !with_state) || n < 2 || offset < 0 ||
            offset > data.len || n > (data.len - offset) / 56) {
        PyBuffer_Release(&data);
        PyErr_SetString(PyExc_ValueError, "kernels: pose_plan: no poses there, or a lead "
                                          "without a state");
        return NULL;
    }
    if (take(block_object, &block, 1) < 0) {
        PyBuffer_Release(&data);
        return NULL;
    }
    if (with_state && take(state_object, &state, 0) < 0) {
        PyBuffer_Release(&data);
        release(&block, 1);
        return NULL;
    }
    Py_ssize_t big = n + before;
    if ((with_state && state.size != 19) || m < 0 || m > block.size / 19 ||
            block.size != 27 + 38 * big - 30 + 19 * (big + m)) {
        PyBuffer_Release(&data);
        release(&state, 1);
        return size_error(&block, 1, "pose_plan: sizes do not match");
    }
    /* block's parts, in the order of the comment above */
    double *slopes = block.data, *times = slopes + 14, *points = times + big,
           *aligned = points + 3 * big, *columns = aligned + 4 * big,
           *bounds = columns + 28 * (big - 1), *scale = bounds + big - 1, *start = scale + big - 1,
           *rows = start + 13, first[7];
    /* Scratch in rows, which block_rows fills last: the times as given, the norms and the
     * quaternions as sent (n each), the knots' unit quaternions, the suspects. */
    double *given = rows, *norms = given + n, *raw = norms + n, *quats = raw + 4 * n,
           *suspects = quats + 4 * big;
    PyObject *suspect_list, *result = NULL;
    int status = PLANNED, out_of_memory = 0;
    Py_ssize_t count = 0;
    double lowest = NAN, peak = NAN, pose[7], *kept = NULL;
    const unsigned char *poses = (const unsigned char *)data.buf + offset;
    /* From here to the rows' figures only held buffers are read and written: the tick thread
     * may run meanwhile. */
    PyThreadState *thread = PyEval_SaveThread();
    for (Py_ssize_t k = 0; k < n; k++) {
        memcpy(pose, poses + 56 * k, sizeof pose);          /* unaligned in the bytes */
        split_rows(1, pose, points + 3 * (before + k), raw + 4 * k);
        given[k] = step * (double)k;
    }
    int good = check_rows(n, given, raw, points + 3 * before, max_time, min_step, silent,
                          max_coordinate, norms, quats + 4 * before);
    if (!good || duplicate_at(n, points + 3 * before, raw, NULL))
        status = REFUSED;
    memcpy(first, points + 3 * before, sizeof(double) * 3);
    memcpy(first + 3, quats + 4 * before, sizeof(double) * 4);
    for (Py_ssize_t k = 0; k < n; k++)
        times[k + before] = before ? lead + given[k] : given[k];
    if (before)
        times[0] = 0.0;
    memset(slopes, 0, sizeof(double) * 14);
    if (with_state) {
        const double *row = state.data;
        memcpy(points, row, sizeof(double) * 3);
        memcpy(quats, row + 3, sizeof(double) * 4);
        memcpy(slopes, row + 7, sizeof(double) * 3);
        rate_from_omega(row + 3, row + 10, slopes + 3);
        memcpy(start, row, sizeof(double) * 3);     /* p, v, q, omega */
        memcpy(start + 3, row + 7, sizeof(double) * 3);
        memcpy(start + 6, row + 3, sizeof(double) * 4);
        memcpy(start + 10, row + 10, sizeof(double) * 3);
        for (int c = 0; c < 7; c++)
            if (!isfinite(slopes[c]) && status == PLANNED)
                status = STATE_NOT_FINITE;
    }
    if (status == PLANNED) {
        int info = solve_pose(big, times, points, quats, shortest, slopes, slopes + 7,
                              min_squared, resolution, aligned, columns, bounds, scale, suspects,
                              &count, &lowest);
        out_of_memory = info < 0;
        status = info ? SINGULAR : PLANNED;
    }
    if (status != PLANNED)
        count = 0;
    else if (count > 0) {       /* the suspects, kept before block_rows overwrites the scratch */
        kept = PyMem_RawMalloc(sizeof(double) * (size_t)count);
        out_of_memory = kept == NULL;
        if (kept != NULL)
            memcpy(kept, suspects, sizeof(double) * (size_t)count);
    }
    if (status == PLANNED && !out_of_memory) {
        block_rows(big, times, columns, big, first_ns, period_ns, big + m, rows);
        if (!figure_values(rows, big + m, big, &peak))
            status = NOT_FINITE_AT_KNOTS;
    }
    PyEval_RestoreThread(thread);
    if (out_of_memory) {
        PyErr_NoMemory();
        goto done;
    }
    suspect_list = index_tuple(kept, count);
    if (suspect_list == NULL)
        goto done;
    result = Py_BuildValue("(idddN(ddd)(dddd))", status, lowest, peak, times[big - 1],
                           suspect_list, first[0], first[1], first[2], first[3], first[4],
                           first[5], first[6]);
done:
    PyMem_RawFree(kept);
    PyBuffer_Release(&data);
    release(&state, 1);
    release(&block, 1);
    return result;
}

static PyMethodDef METHODS[] = {
    {"spline", spline, METH_VARARGS, "Clamped cubic spline coefficients (core/kernels.py)."},
    {"norm_bounds", norm_bounds, METH_VARARGS, "Lower bounds of |z| (core/kernels.py)."},
    {"align_signs", align_signs, METH_VARARGS, "Quaternion signs the short way (kernels.py)."},
    {"pose", pose, METH_VARARGS, "Pose spline samples as rows (core/kernels.py)."},
    {"backward", backward, METH_VARARGS, "Optimal timing, backward pass (core/kernels.py)."},
    {"forward", forward, METH_VARARGS, "Optimal timing, forward pass (core/kernels.py)."},
    {"stage_set_up", stage_set_up, METH_VARARGS, "Optimal timing, stages (core/kernels.py)."},
    {"check_waypoints", check_waypoints, METH_VARARGS, "A request's one-pass check."},
    {"first_duplicate", first_duplicate, METH_VARARGS, "A repeated waypoint (replan.py)."},
    {"split_poses", split_poses, METH_VARARGS, "Poses into positions and wxyz (messages)."},
    {"stage_tops", stage_tops, METH_VARARGS, "Optimal timing, stage tops (core/kernels.py)."},
    {"pose_spline", pose_spline, METH_VARARGS, "The default plan's spline (core/kernels.py)."},
    {"row_figures", row_figures, METH_VARARGS, "Pose rows finite, peak omega (kernels.py)."},
    {"spline_stages", spline_stages, METH_VARARGS, "Optimal timing of a pose spline's stages."},
    {"timed_pose", timed_pose, METH_VARARGS, "A pose spline on an optimal timing (kernels.py)."},
    {"time_at", time_at, METH_VARARGS, "When an optimal timing reaches s (kernels.py)."},
    {"last_difference", last_difference, METH_VARARGS, "Where two splines last differ."},
    {"pose_block", pose_block, METH_VARARGS, "A block of tick rows and its figures."},
    {"row_peaks", row_peaks, METH_VARARGS, "Peak |omega|, |alpha|, |v|, |a| of pose rows."},
    {"pose_plan", pose_plan, METH_VARARGS, "A PoseArray's default plan (ros/direct.py)."},
    {"pose_array_header", pose_array_header, METH_VARARGS, "A PoseArray's CDR header."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef MODULE = {
    PyModuleDef_HEAD_INIT, "_kernels",
    "Compiled planning loops; see orientation_planner/core/kernels.py.", -1, METHODS,
};

/* The interface this source gives (core/kernels.py's VERSION): raise it with every change of
 * a function's name, arguments or results, so that a module left from an earlier build is not
 * taken for this one. */
#define KERNELS_VERSION 11

PyMODINIT_FUNC PyInit__kernels(void)
{
    PyObject *module = PyModule_Create(&MODULE);
    if (module != NULL && PyModule_AddIntConstant(module, "VERSION", KERNELS_VERSION) < 0) {
        Py_DECREF(module);
        return NULL;
    }
    return module;
}
