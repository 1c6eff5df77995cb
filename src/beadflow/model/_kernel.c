/* The regular single-point Kirchhoff ladder of beadflow.model.kirchhoff, compiled.
 *
 * Membrane wall with bending (chi of eq. F(z), layer amplitudes by the boundary-layer form or the exact
 * 4x4 system), the paper's closure (Mackenzie + Kozeny-Carman: W = kappa (-phi - ln(1 - phi))), damped
 * Newton on the Volterra system with Q eliminated, resolution doubling until two flow rates agree.
 * Every step mirrors the numpy code operation by operation (same formulas, same order of the
 * elementwise arithmetic, same acceptance rules and tolerances); only the sums of the matrix products
 * are taken in another order, so results agree to rounding. Anything not regular (a Newton failure at
 * any level, the resolution cap, non-finite end values, a boundary-layer form that would be flagged)
 * returns None: the caller then runs the numpy path from scratch.
 *
 * The Chebyshev matrices come from Python (beadflow.model.kernel: the cached chebyshev module's), one
 * call of the `levels` callable per resolution: (z, J, K) with J the cumulative-integral matrix
 * (row-major, (N+1) x (N+1)) and K the interpolation from the nodes of N/2 to those of N, transposed
 * ((N+1) x (N/2+1)); any object with the buffer protocol (C-contiguous doubles).
 *
 * Compile without contracting a*b+c into fused multiply-adds (setup.py: -ffp-contract=off): numpy's
 * elementwise arithmetic is unfused.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>

#define PHI_MAX 0.99
#define EST_FLOOR 5e-14
#define ROUNDING 1e-14
#define MAX_LEVELS 16
#define MAX_ITER 40
#define MAX_HALVINGS 6

static const double PI = 3.141592653589793;

/* numpy's maximum/minimum: NaN propagates */
static inline double nmax(double a, double b) { return (isnan(a) || a >= b) ? a : b; }
static inline double nmin(double a, double b) { return (isnan(a) || a <= b) ? a : b; }

/* max |x| with numpy's NaN propagation */
static double amax_abs(const double *x, int n) {
    double m = fabs(x[0]);
    for (int i = 1; i < n; i++) {
        double v = fabs(x[i]);
        if (isnan(v)) return v;
        if (v > m) m = v;
    }
    return m;
}

/* y = A x, A row-major n x m; each row summed in order (four rows at a time for throughput) */
static void matvec(const double *A, int n, int m, const double *x, double *y) {
    int j = 0;
    for (; j + 4 <= n; j += 4) {
        const double *a0 = A + (size_t)j * m, *a1 = a0 + m, *a2 = a1 + m, *a3 = a2 + m;
        double s0 = 0.0, s1 = 0.0, s2 = 0.0, s3 = 0.0;
        for (int k = 0; k < m; k++) {
            double xk = x[k];
            s0 += a0[k] * xk;
            s1 += a1[k] * xk;
            s2 += a2[k] * xk;
            s3 += a3[k] * xk;
        }
        y[j] = s0; y[j + 1] = s1; y[j + 2] = s2; y[j + 3] = s3;
    }
    for (; j < n; j++) {
        const double *a = A + (size_t)j * m;
        double s = 0.0;
        for (int k = 0; k < m; k++) s += a[k] * x[k];
        y[j] = s;
    }
}

/* y1 = A x1, y2 = A x2 in one pass over A */
static void matvec2(const double *A, int n, const double *x1, const double *x2, double *y1, double *y2) {
    int j = 0;
    for (; j + 2 <= n; j += 2) {
        const double *a0 = A + (size_t)j * n, *a1 = a0 + n;
        double s0 = 0.0, s1 = 0.0, t0 = 0.0, t1 = 0.0;
        for (int k = 0; k < n; k++) {
            double u = x1[k], v = x2[k];
            s0 += a0[k] * u;
            s1 += a1[k] * u;
            t0 += a0[k] * v;
            t1 += a1[k] * v;
        }
        y1[j] = s0; y1[j + 1] = s1; y2[j] = t0; y2[j + 1] = t1;
    }
    for (; j < n; j++) {
        const double *a = A + (size_t)j * n;
        double s = 0.0, t = 0.0;
        for (int k = 0; k < n; k++) { s += a[k] * x1[k]; t += a[k] * x2[k]; }
        y1[j] = s; y2[j] = t;
    }
}

/* ------------------------------------------------------------------ the paper's closure (laws.py) */

/* laws._w_small: w(phi) = -phi - ln(1 - phi); below 0.2 the atanh series in t = phi/(2 - phi) */
/* 1/(2k + 3), k = 0..9: laws._ATANH_C */
static const double ATANH_C[10] = {1.0 / 3.0, 1.0 / 5.0, 1.0 / 7.0, 1.0 / 9.0, 1.0 / 11.0,
                                   1.0 / 13.0, 1.0 / 15.0, 1.0 / 17.0, 1.0 / 19.0, 1.0 / 21.0};

static double w_small(double phi) {
    if (phi < 0.2) {
        double t = phi / (2.0 - phi);
        double t2 = t * t;
        double pw = 1.0, acc = 0.0;
        for (int k = 0; k < 10; k++) {
            acc += pw * ATANH_C[k];
            pw = pw * t2;
        }
        return 2.0 * t2 / (1.0 + t) + 2.0 * t * t2 * acc;
    }
    return -phi - log1p(-phi);
}

/* laws._h_log1p: log1p(x) - x */
static double h_log1p(double x) {
    if (fabs(x) < 0.05) {
        double p = -x, pw = 1.0, acc = 0.0;
        for (int j = 0; j < 17; j++) {
            acc += pw * (1.0 / (j + 2.0));
            pw = pw * p;
        }
        return -acc * x * x;
    }
    return log1p(x) - x;
}

static double w_fresh(double yp) {
    double s = sqrt(2.0 * yp);
    double start = yp < 0.5 ? s - s * s / 3.0 + pow(s, 3.0) / 36.0 : 1.0 - exp(-1.0 - yp);
    return nmin(nmax(start, 1e-300), 1.0 - 1e-16);
}

/* laws._w_inverse_analytic on n values at once: the loop runs until every value has converged, as the
 * vectorised one does. yp: scratch of n doubles; guess may be NULL. */
static void w_inverse(const double *y, const double *guess, double *phi, double *f, double *yp, int n) {
    for (int i = 0; i < n; i++) yp[i] = nmax(y[i], 0.0);
    if (guess == NULL) {
        for (int i = 0; i < n; i++) {
            phi[i] = w_fresh(yp[i]);
            f[i] = w_small(phi[i]) - yp[i];
        }
    } else {
        int far = 0;
        for (int i = 0; i < n; i++) {
            phi[i] = nmin(nmax(guess[i], 1e-300), 1.0 - 1e-16);
            f[i] = w_small(phi[i]) - yp[i];
            if (fabs(f[i]) > 1e-2 * yp[i]) far = 1;
        }
        if (far) {
            for (int i = 0; i < n; i++) {
                if (fabs(f[i]) > 1e-2 * yp[i]) phi[i] = w_fresh(yp[i]);
                f[i] = w_small(phi[i]) - yp[i];
            }
        }
    }
    for (int it = 0; it < 30; it++) {
        int all_small = 1, all_done = 1;
        /* first pass: the raw Halley step and the common exit */
        for (int i = 0; i < n; i++) {
            double om = 1.0 - phi[i];
            double d = phi[i] / om;
            double d2 = 1.0 / (om * om);
            double step = f[i] / d / (1.0 - 0.5 * f[i] * d2 / (d * d));
            double nw = phi[i] - step;
            int zero = yp[i] == 0.0;
            int small = fabs(nw - phi[i]) <= 1e-8 * nw;
            if (!((small && nw < 1.0) || zero)) { all_small = 0; }
            f[i] = nw; /* the candidate, kept in f until the exit is decided */
        }
        if (all_small) {
            for (int i = 0; i < n; i++) phi[i] = f[i];
            break;
        }
        for (int i = 0; i < n; i++) {
            double nw = f[i];
            if (nw <= 0.0) nw = 0.5 * phi[i];
            if (nw >= 1.0) nw = 0.5 * (1.0 + phi[i]);
            int zero = yp[i] == 0.0;
            if (!(fabs(nw - phi[i]) <= 1e-8 * nw || zero)) all_done = 0;
            phi[i] = nw;
        }
        if (all_done) break;
        for (int i = 0; i < n; i++) f[i] = w_small(phi[i]) - yp[i];
    }
    for (int i = 0; i < n; i++)
        if (!(y[i] > 0.0)) phi[i] = 0.0;
}

/* ------------------------------------------------------------------ the membrane wall (wall.py) */

/* 4x4 solve by Gaussian elimination with partial pivoting (as LAPACK's getrf/getrs) */
static int solve4(double M[4][4], double b[4]) {
    int p[4] = {0, 1, 2, 3};
    for (int c = 0; c < 4; c++) {
        int piv = c;
        double best = fabs(M[c][c]);
        for (int r = c + 1; r < 4; r++)
            if (fabs(M[r][c]) > best) { best = fabs(M[r][c]); piv = r; }
        if (best == 0.0) return -1;
        if (piv != c) {
            for (int k = 0; k < 4; k++) { double t = M[c][k]; M[c][k] = M[piv][k]; M[piv][k] = t; }
            double t = b[c]; b[c] = b[piv]; b[piv] = t;
            int ti = p[c]; p[c] = p[piv]; p[piv] = ti;
        }
        for (int r = c + 1; r < 4; r++) {
            double l = M[r][c] / M[c][c];
            for (int k = c + 1; k < 4; k++) M[r][k] -= l * M[c][k];
            b[r] -= l * b[c];
        }
    }
    for (int r = 3; r >= 0; r--) {
        double s = b[r];
        for (int k = r + 1; k < 4; k++) s -= M[r][k] * b[k];
        b[r] = s / M[r][r];
    }
    return 0;
}

typedef struct {
    double P, L, S, T, Phi;
    double A, Om, amps[4];
    int exact; /* treatment: 1 exact amplitudes, 0 boundary-layer form */
} Wall;

/* MembraneWall.amplitudes; returns -1 where the numpy path would warn (boundary-layer form flagged) */
static int wall_amplitudes(Wall *w, double rtol, int chi_form) {
    const double G = 1.0 / 3.0;
    double A = w->S + 6.0 * G;
    double Om = pow((w->S + 6.0 * G) / (4.0 * w->S * w->T), 0.25);
    double a1 = -(w->P + w->L) / A, a3 = -w->P / A;
    double neglected = 2.0 * exp(-Om);
    int use_bl;
    w->A = A;
    w->Om = Om;
    if (chi_form == 2) { /* boundary-layer */
        if (neglected > rtol) return -1;
        use_bl = 1;
    } else if (chi_form == 1) {
        use_bl = 0;
    } else {
        use_bl = neglected < 1e-3 * rtol;
    }
    if (use_bl) {
        w->amps[0] = a1;
        w->amps[1] = a1 + w->L / (Om * A);
        w->amps[2] = a3;
        w->amps[3] = a3 - w->L / (Om * A);
        w->exact = 0;
        return 0;
    }
    double e = exp(-Om), c = cos(Om), s = sin(Om);
    double M[4][4] = {
        {1.0, 0.0, e * c, e * s},
        {-Om, Om, Om * e * (c + s), -Om * e * (c - s)},
        {e * c, e * s, 1.0, 0.0},
        {-Om * e * (c + s), Om * e * (c - s), Om, -Om},
    };
    double rhs[4] = {-((w->P + w->L) / A), -(-w->L / A), -(w->P / A), -(-w->L / A)};
    if (solve4(M, rhs) != 0) return -2;
    for (int k = 0; k < 4; k++) w->amps[k] = rhs[k];
    w->exact = 1;
    return 0;
}

/* MembraneWall.shape on the nodes z: chi and chi' */
static void wall_shape(const Wall *w, const double *z, int n, double *chi, double *dchi) {
    double Om = w->Om, A = w->A;
    double dF0 = -w->L / A;
    for (int j = 0; j < n; j++) {
        double u = 1.0 - z[j];
        double e0 = exp(-Om * z[j]), e1 = exp(-Om * u);
        double c0 = cos(Om * z[j]), s0 = sin(Om * z[j]);
        double c1 = cos(Om * u), s1 = sin(Om * u);
        double b[4] = {e0 * c0, e0 * s0, e1 * c1, e1 * s1};
        double db[4] = {-Om * e0 * (c0 + s0), Om * e0 * (c0 - s0), Om * e1 * (c1 + s1), -Om * e1 * (c1 - s1)};
        double sb = 0.0, sdb = 0.0;
        for (int k = 0; k < 4; k++) {
            sb += w->amps[k] * b[k];
            sdb += w->amps[k] * db[k];
        }
        chi[j] = (w->P + w->L * (1.0 - z[j])) / A + sb;
        dchi[j] = dF0 + sdb;
    }
}

/* ------------------------------------------------------------------ one level (kirchhoff._Problem) */

typedef struct {
    int N, n;            /* n = N + 1 nodes */
    const double *z, *J; /* nodes, cumulative-integral matrix */
    double Phi, kappa, W0, dW, Wcap, G1;
    double *chi, *dchi, *Gc;
    /* scratch */
    double *W, *cd, *sc1, *sc2, *sc3, *sc4, *sc5, *sc6, *yp, *f;
} Level;

/* _evaluate: Q, phi, R and bad at V (phi_guess may be NULL) */
static int evaluate(Level *pb, const double *V, const double *guess, double *Q, double *phi, double *R) {
    int n = pb->n, bad = 0, finite = 1;
    double q = (V[n - 1] - pb->dW) / pb->G1;
    double *W = pb->W;
    for (int j = 0; j < n; j++) {
        W[j] = pb->W0 + V[j] - q * pb->Gc[j];
        if (!isfinite(W[j])) finite = 0;
        else if (W[j] > pb->Wcap) bad = 1;
    }
    if (!finite) bad = 1;
    for (int j = 0; j < n; j++) {
        double w = W[j];
        W[j] = isfinite(w) ? nmin(nmax(w, 0.0), pb->Wcap) / pb->kappa : 0.0;
    }
    w_inverse(W, guess, phi, pb->f, pb->yp, n);
    for (int j = 0; j < n; j++) {
        double p = phi[j];
        double c = 4.0 * PI * pow(p, 3.0) / (3.0 * (1.0 - p) * (1.0 - pb->Phi));
        pb->cd[j] = c * pb->dchi[j];
    }
    matvec(pb->J, n, n, pb->cd, R);
    for (int j = 0; j < n; j++) R[j] = V[j] - R[j];
    *Q = q;
    return bad;
}

/* _newton_step: the Newton direction dV */
static void newton_step(Level *pb, const double *phi, const double *R, double *dV) {
    int n = pb->n;
    double *k = pb->sc1, *kG = pb->sc2, *E = pb->sc3, *f2 = pb->sc4, *t1 = pb->sc5, *t2 = pb->sc6;
    double *eE = pb->W, *ek = pb->cd; /* W and cd are free between evaluations */
    double Phi = pb->Phi;
    for (int j = 0; j < n; j++) {
        double p = phi[j];
        double ratio = 3.0 * p * (3.0 - 2.0 * p) * (1.0 - Phi) / ((1.0 - p) * Phi);
        k[j] = ratio * pb->dchi[j];
        kG[j] = k[j] * pb->Gc[j];
    }
    matvec2(pb->J, n, k, kG, E, f2);
    for (int j = 0; j < n; j++) {
        double e = nmin(nmax(E[j], -600.0), 600.0);
        eE[j] = exp(e);
        ek[j] = exp(-e) * k[j];
        t1[j] = ek[j] * -R[j];
        t2[j] = ek[j] * f2[j];
    }
    matvec2(pb->J, n, t1, t2, E, k); /* E <- J[ek (-R)], k <- J[ek f2] */
    double y1N = -R[n - 1] + eE[n - 1] * E[n - 1];
    double y2N = f2[n - 1] + eE[n - 1] * k[n - 1];
    double dQ = y1N / (pb->G1 + y2N);
    for (int j = 0; j < n; j++) {
        double y1 = -R[j] + eE[j] * E[j];
        double y2 = f2[j] + eE[j] * k[j];
        double d = y1 - dQ * y2;
        dV[j] = isfinite(d) ? d : 0.0;
    }
}

/* _newton for one point: returns 1 if converged (ok); V, Q, phi updated in place */
static int newton(Level *pb, double *V, double tol, double *Qout, double *phi, int *iters, double *work) {
    int n = pb->n;
    double *R = work, *dV = work + n, *Vt = work + 2 * n, *phit = work + 3 * n, *Rt = work + 4 * n;
    double history[MAX_ITER + 1];
    double Q, rn;
    int done = 0, failed = 0, it = 0;
    evaluate(pb, V, NULL, &Q, phi, R);
    rn = amax_abs(R, n);
    history[0] = rn;
    for (int k = 0; k < MAX_ITER; k++) {
        if (done || failed) break;
        newton_step(pb, phi, R, dV);
        double step_max = amax_abs(dV, n);
        /* _line_search */
        double lam = 1.0, Qt;
        int pending;
        for (int j = 0; j < n; j++) Vt[j] = V[j] + dV[j];
        int badt = evaluate(pb, Vt, phi, &Qt, phit, Rt);
        double rnt = amax_abs(Rt, n);
        int accept = !badt && ((rnt <= 0.75 * rn) || (step_max <= tol));
        if (accept) {
            pending = 0;
        } else {
            pending = 1;
            lam *= 0.5;
            for (int bt = 0; bt < MAX_HALVINGS; bt++) {
                for (int j = 0; j < n; j++) Vt[j] = V[j] + lam * dV[j];
                badt = evaluate(pb, Vt, phi, &Qt, phit, Rt);
                rnt = amax_abs(Rt, n);
                int small = lam * step_max <= tol;
                accept = !badt && ((rnt <= (1.0 - 0.25 * lam) * rn) || small);
                if (accept) { pending = 0; break; }
                lam *= 0.5;
            }
        }
        if (accept) {
            memcpy(V, Vt, n * sizeof(double));
            memcpy(phi, phit, n * sizeof(double));
            memcpy(R, Rt, n * sizeof(double));
            Q = Qt;
            rn = rnt;
        }
        double floor = ROUNDING * amax_abs(V, n);
        int newly_done = !pending && lam == 1.0 && step_max <= nmax(tol, floor);
        done |= newly_done;
        failed |= pending;
        it += 1;
        history[k + 1] = rn;
        if (k >= 5) failed |= !done && (rn > 0.9 * history[k + 1 - 5]);
    }
    *iters = it;
    *Qout = Q;
    return done && !failed && isfinite(Q);
}

/* ------------------------------------------------------------------ Python glue */

typedef struct {
    Py_buffer z, J, K;
    int have_K;
} LevelBuffers;

static void release_levels(LevelBuffers *lb, int count) {
    for (int i = 0; i < count; i++) {
        PyBuffer_Release(&lb[i].z);
        PyBuffer_Release(&lb[i].J);
        if (lb[i].have_K) PyBuffer_Release(&lb[i].K);
    }
}

static int get_buffer(PyObject *obj, Py_buffer *view, Py_ssize_t expect, const char *what) {
    if (PyObject_GetBuffer(obj, view, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0) return -1;
    if (view->itemsize != 8 || (view->format != NULL && strcmp(view->format, "d") != 0) ||
        view->len != expect * (Py_ssize_t)sizeof(double)) {
        PyBuffer_Release(view);
        PyErr_Format(PyExc_ValueError, "kernel: %s has the wrong type or size", what);
        return -1;
    }
    return 0;
}

PyDoc_STRVAR(ladder_doc,
"ladder(P, L, S, T, Phi, rtol, chi_form, n_max, levels, profiles=0) -> tuple or None\n\n"
"The regular single-point Kirchhoff ladder (membrane wall with bending, the paper's closure).\n"
"chi_form: 0 auto, 1 exact, 2 boundary-layer. levels(N) -> (z, J, K) (see the module's header).\n"
"Returns (Q, N, iterations, est, exact, phi, chi, summary, prof) with phi, chi bytearrays of N + 1\n"
"doubles, summary = (max|eps|, min margin, min p, max p, max phi, D_z(1), 0 < phi < 1, finite) and\n"
"prof = (p, D_z, u_z, eps_zz) as bytearrays if profiles else None; or None when the point is not\n"
"regular (the numpy path then solves it).");

static PyObject *ladder(PyObject *self, PyObject *args) {
    double P, L, S, T, Phi, rtol;
    int chi_form, n_max, want_profiles = 0;
    PyObject *levels;
    if (!PyArg_ParseTuple(args, "ddddddiiO|i:ladder", &P, &L, &S, &T, &Phi, &rtol, &chi_form, &n_max, &levels,
                          &want_profiles))
        return NULL;
    const double G = 1.0 / 3.0;
    Wall w = {P, L, S, T, Phi, 0.0, 0.0, {0, 0, 0, 0}, 0};
    if (wall_amplitudes(&w, rtol, chi_form) != 0) Py_RETURN_NONE;
    /* _end_values */
    double load = P + L;
    double om = 1.0 - Phi;
    double kappa = 4.0 * PI * Phi / (9.0 * (om * om));
    double varphi = Phi / (1.0 + 9.0 * load * (1.0 - Phi) / 4.0);
    double W0 = kappa * w_small(varphi);
    double Wcap = kappa * w_small(PHI_MAX);
    double u = 9.0 * load * (1.0 - Phi) / 4.0;
    double d = Phi * u / (1.0 + u);
    double x = d / (1.0 - Phi);
    double dW = kappa * (d * Phi / (1.0 - Phi) + h_log1p(x));
    if (!isfinite(dW) || !isfinite(W0) || !isfinite(Wcap)) Py_RETURN_NONE;
    double tol_rel = nmin(1e-3 * rtol, 1e-6);
    double scale = nmax(fabs(dW), 1e-300);
    double tol = nmax(tol_rel * scale, 1e-15 * scale);

    int ladderN[MAX_LEVELS], nlev = 0;
    for (int N = rtol >= 1e-6 ? 16 : 32; N <= n_max && nlev < MAX_LEVELS; N *= 2) ladderN[nlev++] = N;
    if (nlev == 0) Py_RETURN_NONE;
    int nbig = ladderN[nlev - 1] + 1;

    /* workspace: 3 level arrays, 10 scratch, 5 Newton, 2 previous-level */
    double *mem = (double *)malloc(sizeof(double) * (size_t)nbig * 21);
    if (mem == NULL) return PyErr_NoMemory();
    Level pb;
    memset(&pb, 0, sizeof(pb));
    double **slots[] = {&pb.chi, &pb.dchi, &pb.Gc, &pb.W, &pb.cd, &pb.sc1, &pb.sc2, &pb.sc3, &pb.sc4,
                        &pb.sc5, &pb.sc6, &pb.yp, &pb.f};
    for (int i = 0; i < 13; i++) *slots[i] = mem + (size_t)i * nbig;
    double *V = mem + (size_t)13 * nbig, *phi = mem + (size_t)14 * nbig, *prevV = mem + (size_t)15 * nbig;
    double *work = mem + (size_t)16 * nbig; /* 5 arrays */

    LevelBuffers lb[MAX_LEVELS];
    int nbuf = 0;
    PyObject *result = NULL;
    int regular = 0, it_total = 0, Nfinal = 0;
    double Qfinal = 0.0, est_final = 0.0, prevQ = NAN;
    pb.Phi = Phi;
    pb.kappa = kappa;
    pb.W0 = W0;
    pb.dW = dW;
    pb.Wcap = Wcap;

    for (int lev = 0; lev < nlev; lev++) {
        int N = ladderN[lev], n = N + 1;
        PyObject *got = PyObject_CallFunction(levels, "i", N);
        if (got == NULL) goto fail;
        if (!PyTuple_Check(got) || PyTuple_GET_SIZE(got) != 3) {
            Py_DECREF(got);
            PyErr_SetString(PyExc_TypeError, "kernel: levels(N) must return (z, J, K)");
            goto fail;
        }
        LevelBuffers *b = &lb[nbuf];
        b->have_K = 0;
        if (get_buffer(PyTuple_GET_ITEM(got, 0), &b->z, n, "z") < 0) { Py_DECREF(got); goto fail; }
        if (get_buffer(PyTuple_GET_ITEM(got, 1), &b->J, (Py_ssize_t)n * n, "J") < 0) {
            PyBuffer_Release(&b->z);
            Py_DECREF(got);
            goto fail;
        }
        if (lev > 0) {
            if (get_buffer(PyTuple_GET_ITEM(got, 2), &b->K, (Py_ssize_t)n * (N / 2 + 1), "K") < 0) {
                PyBuffer_Release(&b->z);
                PyBuffer_Release(&b->J);
                Py_DECREF(got);
                goto fail;
            }
            b->have_K = 1;
        }
        nbuf++;
        Py_DECREF(got); /* the buffers keep the arrays alive */
        pb.N = N;
        pb.n = n;
        pb.z = (const double *)b->z.buf;
        pb.J = (const double *)b->J.buf;
        wall_shape(&w, pb.z, n, pb.chi, pb.dchi);
        for (int j = 0; j < n; j++) pb.W[j] = pow(1.0 + pb.chi[j], -4.0);
        matvec(pb.J, n, n, pb.W, pb.Gc);
        pb.G1 = pb.Gc[n - 1];
        if (lev > 0) {
            matvec((const double *)b->K.buf, n, N / 2 + 1, prevV, V);
        } else {
            double *Wr = pb.sc1, *phir = pb.sc2;
            for (int j = 0; j < n; j++) Wr[j] = nmax(W0 + dW * pb.Gc[j] / pb.G1, 0.0) / kappa;
            w_inverse(Wr, NULL, phir, pb.f, pb.yp, n);
            for (int j = 0; j < n; j++) {
                double p = phir[j];
                double c = 4.0 * PI * pow(p, 3.0) / (3.0 * (1.0 - p) * (1.0 - Phi));
                pb.cd[j] = c * pb.dchi[j];
            }
            matvec(pb.J, n, n, pb.cd, V);
        }
        double Q;
        int its;
        int ok = newton(&pb, V, tol, &Q, phi, &its, work);
        it_total += its;
        if (!ok) break; /* not regular */
        double Qmag = -Q;
        double est = fabs(Qmag - prevQ) / nmax(fabs(Qmag), 1e-300);
        est = Qmag == 0.0 ? 0.0 : nmax(est, EST_FLOOR);
        if (est <= rtol) {
            regular = 1;
            Qfinal = Qmag;
            est_final = est;
            Nfinal = N;
            break;
        }
        prevQ = Qmag;
        memcpy(prevV, V, n * sizeof(double));
    }
    if (!regular) {
        result = Py_None;
        Py_INCREF(result);
        goto done;
    }
    {
        /* diagnostics.profiles / self_check / summarise, reduced to what a point's fields need */
        int n = Nfinal + 1;
        const double *z = pb.z, *Jlast = pb.J + (size_t)(n - 1) * n;
        double max_eps = 0.0, mmin = 0.0, pmin = 0.0, pmax = 0.0, phimax = 0.0, Dz1 = 0.0;
        double *eps_p = pb.sc1, *p_p = pb.sc2, *uz_p = pb.sc3, *Dz_p = pb.sc4;
        int inside = 1, fin = 1;
        for (int j = 0; j < n; j++) {
            double ph = phi[j], ch = pb.chi[j];
            double eps = (ph - Phi) / (1.0 - Phi) - 2.0 * ch;
            double pm = nmax(ph, 1e-300);
            double sigma = 4.0 / (9.0 * pm) * (pm - Phi) / (1.0 - Phi);
            double p = P + L * (1.0 - z[j]) + sigma - 4.0 * G * ch;
            double margin = P + L * (1.0 - z[j]) + 2.0 * G * (ph - Phi) / (1.0 - Phi) - 6.0 * G * ch;
            if (!(ph > 0.0 && ph < 1.0)) inside = 0;
            if (!(isfinite(p) && isfinite(eps))) fin = 0;
            double ae = fabs(eps);
            if (j == 0) { max_eps = ae; mmin = margin; pmin = p; pmax = p; phimax = ph; }
            else {
                max_eps = nmax(max_eps, ae);
                mmin = nmin(mmin, margin);
                pmin = nmin(pmin, p);
                pmax = nmax(pmax, p);
                phimax = nmax(phimax, ph);
            }
            Dz1 += Jlast[j] * eps;
            eps_p[j] = eps;
            p_p[j] = p;
            uz_p[j] = (1.0 + eps) * (1.0 - ph) / (1.0 - Phi) * Qfinal / PI;
        }
        PyObject *prof = Py_None;
        Py_INCREF(prof);
        if (want_profiles) { /* the rest of diagnostics.profiles: p, D_z = J eps, u_z, eps_zz */
            matvec(pb.J, n, n, eps_p, Dz_p);
            Py_ssize_t nb = (Py_ssize_t)n * sizeof(double);
            Py_DECREF(prof);
            prof = Py_BuildValue("(NNNN)", PyByteArray_FromStringAndSize((const char *)p_p, nb),
                                 PyByteArray_FromStringAndSize((const char *)Dz_p, nb),
                                 PyByteArray_FromStringAndSize((const char *)uz_p, nb),
                                 PyByteArray_FromStringAndSize((const char *)eps_p, nb));
            if (prof == NULL) goto fail;
        }
        PyObject *phi_b = PyByteArray_FromStringAndSize((const char *)phi, (Py_ssize_t)n * sizeof(double));
        PyObject *chi_b = PyByteArray_FromStringAndSize((const char *)pb.chi, (Py_ssize_t)n * sizeof(double));
        if (phi_b == NULL || chi_b == NULL) {
            Py_XDECREF(phi_b);
            Py_XDECREF(chi_b);
            Py_DECREF(prof);
            goto fail;
        }
        result = Py_BuildValue("(diidiNN(ddddddii)N)", Qfinal, Nfinal, it_total, est_final, w.exact, phi_b, chi_b,
                               max_eps, mmin, pmin, pmax, phimax, Dz1, inside, fin, prof);
    }
    goto done;
fail:
    result = NULL;
done:
    release_levels(lb, nbuf);
    free(mem);
    return result;
}

PyDoc_STRVAR(w_inverse_doc,
"w_inverse(y, out) -> None\n\n"
"laws._w_inverse_analytic without a guess: out[i] solves -phi - ln(1 - phi) = y[i] (buffers of doubles).");

static PyObject *py_w_inverse(PyObject *self, PyObject *args) {
    PyObject *yo, *oo;
    if (!PyArg_ParseTuple(args, "OO:w_inverse", &yo, &oo)) return NULL;
    Py_buffer yb, ob;
    if (PyObject_GetBuffer(yo, &yb, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0) return NULL;
    Py_ssize_t n = yb.len / (Py_ssize_t)sizeof(double);
    if (yb.itemsize != 8 || (yb.format != NULL && strcmp(yb.format, "d") != 0)) {
        PyBuffer_Release(&yb);
        PyErr_SetString(PyExc_ValueError, "kernel: y must hold doubles");
        return NULL;
    }
    if (PyObject_GetBuffer(oo, &ob, PyBUF_C_CONTIGUOUS | PyBUF_WRITABLE | PyBUF_FORMAT) < 0) {
        PyBuffer_Release(&yb);
        return NULL;
    }
    if (ob.itemsize != 8 || ob.len != yb.len || n == 0) {
        PyBuffer_Release(&yb);
        PyBuffer_Release(&ob);
        PyErr_SetString(PyExc_ValueError, "kernel: out must be doubles of the size of y (not empty)");
        return NULL;
    }
    double *scratch = (double *)malloc(sizeof(double) * (size_t)(2 * n));
    if (scratch == NULL) {
        PyBuffer_Release(&yb);
        PyBuffer_Release(&ob);
        return PyErr_NoMemory();
    }
    w_inverse((const double *)yb.buf, NULL, (double *)ob.buf, scratch, scratch + n, (int)n);
    free(scratch);
    PyBuffer_Release(&yb);
    PyBuffer_Release(&ob);
    Py_RETURN_NONE;
}

static PyMethodDef methods[] = {
    {"ladder", ladder, METH_VARARGS, ladder_doc},
    {"w_inverse", py_w_inverse, METH_VARARGS, w_inverse_doc},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "_kernel",
    "Compiled single-point Kirchhoff ladder of beadflow.model.kirchhoff (see beadflow.model.kernel).", -1, methods,
    NULL, NULL, NULL, NULL,
};

PyMODINIT_FUNC PyInit__kernel(void) { return PyModule_Create(&module); }
