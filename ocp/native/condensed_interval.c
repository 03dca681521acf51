/* One interval of the condensed Radau NLP (ocp/condensed.py): its collocation states Z solved from G(Z; y) = 0 by
 * Newton's method, the interval's outputs r(Z, z), their Jacobian and the Lagrangian Hessian of the implicit
 * function, as CasADi external functions (the C API CasADi generates: arg, res, iw, w, mem).
 *
 * z = (T, x_k, u_k, x_{k+1}) scaled, its first NY entries y = (T, x_k, u_k) are what Z depends on; q the
 * interval's constants (its mesh fraction, the model parameters, the scales); Zg the guess of Z; slot the
 * interval's slot tag: its slot's number plus MAX_SLOTS times the take it belongs to (ocp/condensed.py take_slots),
 * so that a root is reused only within one take, never from a take the slots wrapped around from. The residual's
 * pieces come from CasADi-generated SX functions (cond_newton, cond_outputs, cond_first, cond_second, compiled
 * beside this file; the sizes in condensed_sizes.h):
 *
 *   Z_y = -G_Z^-1 G_y,   J = r_z + r_Z Z_y (on y's columns),
 *   G_Z^T nu = -r_Z^T lam,   H = W^T Hess_{(Z,y)}(lam^T r + nu^T G) W,  W = [Z_y; I].
 *
 * Each slot keeps its last root and the LU factors of G_Z there: the value, the Jacobian and the Hessian at one
 * point (what an interior-point iteration asks for) run Newton once, and a new point starts Newton from the slot's
 * last root moved by its sensitivities while the constants and the guess are unchanged (within one NLP solve),
 * else from Zg. Where no root is found within NEWTON_ITERATIONS (or G_Z is singular), or the model is not finite
 * at the point (outside its domain), the value is FAILED_RESIDUAL in every row and the derivatives are zero: finite,
 * so the solver's line search rejects the point by its infeasibility and shortens its step (FATROP, given NaNs or an
 * evaluation error, can take the point and then loop without end on a KKT system of NaNs); the root and the
 * adjoint, read only at a solver's answer, return 1 without a root.
 */
#include <math.h>
#include <string.h>

#include "condensed_sizes.h"

typedef long long int casadi_int;
typedef double casadi_real;
#define EXPORT __attribute__((visibility("default")))
/* The dense kernels (Newton's LU, the sensitivities' solve, the Hessian's and the products' loops) also built for
 * AVX2 where the compiler can dispatch on the processor at load time (x86-64 with glibc's ifunc); the same operations
 * in the same order (no FMA contraction: AVX2 alone does not enable it), so the same results on any processor. */
#if defined(__x86_64__) && defined(__GLIBC__) && defined(__has_attribute)
#if __has_attribute(target_clones)
#define WIDE __attribute__((target_clones("avx2", "default")))
#endif
#endif
#ifndef WIDE
#define WIDE
#endif

int cond_newton(const casadi_real** arg, casadi_real** res, casadi_int* iw, casadi_real* w, int mem);
int cond_outputs(const casadi_real** arg, casadi_real** res, casadi_int* iw, casadi_real* w, int mem);
int cond_first(const casadi_real** arg, casadi_real** res, casadi_int* iw, casadi_real* w, int mem);
int cond_second(const casadi_real** arg, casadi_real** res, casadi_int* iw, casadi_real* w, int mem);

typedef struct {
    int valid, converged, sensitive; /* sensitive: Zy, rZ, rz hold the first derivatives at Z */
    double taken;                    /* the take whose root the slot holds */
    double z[NZ], q[NQ], Zg[NC], Z[NC], LU[NC * NC], Zy[NC * NY], rZ[NR * NC], rz[NR * NZ];
    int piv[NC];
} Slot;

static Slot slots[MAX_SLOTS];
/* the generated pieces' and the Hessian's scratch, one per thread: two threads' calls never share it (the slots are
 * shared: one solve of a transcription at a time) */
static _Thread_local casadi_int iw_[SZ_IW + 1];
static _Thread_local double w_[SZ_W + 1];
static const double zeros_[NZ + NQ + NC + NR + 1];

/* LU with partial pivoting of the n x n column-major A in place (P A = L U); 1 if singular. */
WIDE static int lu(double* A, int* piv, int n) {
    for (int k = 0; k < n; ++k) {
        int p = k;
        for (int i = k + 1; i < n; ++i)
            if (fabs(A[i + k * n]) > fabs(A[p + k * n])) p = i;
        if (!(fabs(A[p + k * n]) > 0.0)) return 1;
        piv[k] = p;
        if (p != k)
            for (int j = 0; j < n; ++j) {
                double t = A[k + j * n];
                A[k + j * n] = A[p + j * n];
                A[p + j * n] = t;
            }
        double inv = 1.0 / A[k + k * n];
        for (int i = k + 1; i < n; ++i) A[i + k * n] *= inv;
        for (int j = k + 1; j < n; ++j) {
            double a = A[k + j * n];
            if (a != 0.0)
                for (int i = k + 1; i < n; ++i) A[i + j * n] -= A[i + k * n] * a;
        }
    }
    return 0;
}

/* A x = b, b overwritten by x. */
WIDE static void lu_solve(const double* LU, const int* piv, double* b, int n) {
    for (int k = 0; k < n; ++k) {
        double t = b[k];
        b[k] = b[piv[k]];
        b[piv[k]] = t;
    }
    for (int k = 0; k < n; ++k)
        for (int i = k + 1; i < n; ++i) b[i] -= LU[i + k * n] * b[k];
    for (int k = n - 1; k >= 0; --k) {
        b[k] /= LU[k + k * n];
        for (int i = 0; i < k; ++i) b[i] -= LU[i + k * n] * b[k];
    }
}

/* A X = B for the m columns of B (n x m column-major, m <= NY), overwritten by X: lu_solve's operations on each
 * column, done row by row over all columns at once (the inner loops contiguous). */
WIDE static void lu_solve_columns(const double* LU, const int* piv, double* B, int n, int m) {
    double T[NC * NY]; /* row-major: T[i * m + c] */
    for (int c = 0; c < m; ++c)
        for (int i = 0; i < n; ++i) T[i * m + c] = B[i + c * n];
    for (int k = 0; k < n; ++k)
        if (piv[k] != k)
            for (int c = 0; c < m; ++c) {
                double t = T[k * m + c];
                T[k * m + c] = T[piv[k] * m + c];
                T[piv[k] * m + c] = t;
            }
    for (int k = 0; k < n; ++k)
        for (int i = k + 1; i < n; ++i) {
            double l = LU[i + k * n];
            if (l != 0.0)
                for (int c = 0; c < m; ++c) T[i * m + c] -= l * T[k * m + c];
        }
    for (int k = n - 1; k >= 0; --k) {
        double d = LU[k + k * n];
        for (int c = 0; c < m; ++c) T[k * m + c] /= d;
        for (int i = 0; i < k; ++i) {
            double u = LU[i + k * n];
            if (u != 0.0)
                for (int c = 0; c < m; ++c) T[i * m + c] -= u * T[k * m + c];
        }
    }
    for (int c = 0; c < m; ++c)
        for (int i = 0; i < n; ++i) B[i + c * n] = T[i * m + c];
}

/* A^T x = b, b overwritten by x. */
WIDE static void lu_solve_transposed(const double* LU, const int* piv, double* b, int n) {
    for (int k = 0; k < n; ++k) {
        double s = b[k];
        for (int i = 0; i < k; ++i) s -= LU[i + k * n] * b[i];
        b[k] = s / LU[k + k * n];
    }
    for (int k = n - 1; k >= 0; --k) {
        double s = b[k];
        for (int i = k + 1; i < n; ++i) s -= LU[i + k * n] * b[i];
        b[k] = s;
    }
    for (int k = n - 1; k >= 0; --k) {
        double t = b[k];
        b[k] = b[piv[k]];
        b[piv[k]] = t;
    }
}

/* Newton from Z (in place) on the slot's LU buffer, until a step is at most NEWTON_TOLERANCE: 0 if converged, the
 * LU factors of G_Z kept (at the point before the last step, which moved Z by no more than the tolerance). */
WIDE static int newton(Slot* s, double* Z, const double* z, const double* q) {
    double G[NC];
    const double* arg[3] = {Z, z, q};
    double* res[2] = {G, s->LU};
    for (int it = 0; it <= NEWTON_ITERATIONS; ++it) {
        if (cond_newton(arg, res, iw_, w_, 0) || lu(s->LU, s->piv, NC)) return 1;
        lu_solve(s->LU, s->piv, G, NC);
        double step = 0.0;
        for (int i = 0; i < NC; ++i) {
            double a = fabs(G[i]);
            if (!(a <= step)) step = isnan(a) ? INFINITY : a;
            Z[i] -= G[i];
        }
        if (step <= NEWTON_TOLERANCE) return 0;
        if (!isfinite(step)) return 1;
    }
    return 1;
}

/* The slot's root at (z, q) from the guess Zg: cached, else Newton from the slot's last root moved by its
 * sensitivities (when it was found from the same q and Zg: within one NLP solve), else from Zg; k a valid slot
 * (INPUTS checks it). 0 if found. A root is only ever reused for the same guess: the collocation equations may have
 * other roots far from the guess. */
static int root(int k, double taken, const double* z, const double* q, const double* Zg) {
    Slot* s = &slots[k];
    int same = s->valid && s->taken == taken && !memcmp(s->q, q, sizeof s->q) && !memcmp(s->Zg, Zg, sizeof s->Zg);
    if (same && !memcmp(s->z, z, sizeof s->z)) return !s->converged;
    double Z[NC];
    memcpy(Z, same ? s->Z : Zg, sizeof Z);
    if (same && s->sensitive)
        for (int c = 0; c < NY; ++c) {
            double dy = z[c] - s->z[c];
            if (dy != 0.0)
                for (int i = 0; i < NC; ++i) Z[i] += s->Zy[i + c * NC] * dy;
        }
    int failed = newton(s, Z, z, q);
    if (failed && same) {
        memcpy(Z, Zg, sizeof Z);
        failed = newton(s, Z, z, q);
    }
    memcpy(s->Z, Z, sizeof Z);
    memcpy(s->z, z, sizeof s->z);
    memcpy(s->q, q, sizeof s->q);
    memcpy(s->Zg, Zg, sizeof s->Zg);
    s->taken = taken;
    s->valid = 1;
    s->sensitive = 0;
    s->converged = !failed;
    return failed;
}

static const double* given(const double* a) { return a ? a : zeros_; }

/* The residual [scaled] of every row where the interval has no root: far beyond any infeasibility a solver accepts. */
#define FAILED_RESIDUAL 1e10

/* out[0..size) = fill (if asked for): the answer of an evaluation at a point without a usable value. */
static int unusable(double* out, int size, double fill) {
    if (out)
        for (int i = 0; i < size; ++i) out[i] = fill;
    return 0;
}

/* out as it is if every entry is finite, else unusable. */
static int finite_or(double* out, int size, double fill) {
    for (int i = 0; i < size; ++i)
        if (!isfinite(out[i])) return unusable(out, size, fill);
    return 0;
}

/* The inputs and the slot's root; where there is none, the output of `size` is `fill` (an evaluation the solver
 * reads), or the call fails (fill NAN: the root and the adjoint). */
#define INPUTS(size, fill)                                                                      \
    const double *z = given(arg[0]), *q = given(arg[1]), *Zg = given(arg[2]);                  \
    double tag = given(arg[3])[0];                                                              \
    if (!(tag >= 0.0 && tag < 9007199254740992.0) || tag != floor(tag)) return 1;               \
    int k = (int)fmod(tag, MAX_SLOTS);                                                          \
    if (root(k, floor(tag / MAX_SLOTS), z, q, Zg)) return isnan(fill) ? 1 : unusable(res[0], (size), (fill)); \
    Slot* s = &slots[k];

/* The sensitivities Z_y (NC x NY) and the first-derivative pieces r_Z, r_z at the slot's root, kept in it. */
static int first(Slot* s, const double* z, const double* q) {
    if (s->sensitive) return 0;
    const double* arg[3] = {s->Z, z, q};
    double* res[3] = {s->Zy, s->rZ, s->rz};
    if (cond_first(arg, res, iw_, w_, 0)) return 1; /* Zy holds G_y here */
    lu_solve_columns(s->LU, s->piv, s->Zy, NC, NY);
    for (int i = 0; i < NC * NY; ++i) s->Zy[i] = -s->Zy[i];
    s->sensitive = 1;
    return 0;
}

EXPORT int condensed_value(const casadi_real** arg, casadi_real** res, casadi_int* iw, casadi_real* w, int mem) {
    INPUTS(NR, FAILED_RESIDUAL)
    if (!res[0]) return 0;
    const double* a[3] = {s->Z, z, q};
    if (cond_outputs(a, res, iw_, w_, 0)) return 1;
    return finite_or(res[0], NR, FAILED_RESIDUAL);
}

EXPORT int condensed_root(const casadi_real** arg, casadi_real** res, casadi_int* iw, casadi_real* w, int mem) {
    INPUTS(NC, NAN)
    if (res[0]) memcpy(res[0], s->Z, sizeof s->Z);
    return 0;
}

WIDE EXPORT int condensed_jacobian(const casadi_real** arg, casadi_real** res, casadi_int* iw, casadi_real* w, int mem) {
    INPUTS(NR * NZ, 0.0)
    if (!res[0]) return 0;
    if (first(s, z, q)) return 1;
    const double *Zy = s->Zy, *rZ = s->rZ;
    double* J = res[0];
    memcpy(J, s->rz, sizeof s->rz);
    for (int j = 0; j < NC; ++j) /* r_Z is sparse: each row picks a point's states */
        for (int k = RZ_START[j]; k < RZ_START[j + 1]; ++k) {
            int i = RZ_ROW[k];
            double a = rZ[i + j * NR];
            for (int c = 0; c < NY; ++c) J[i + c * NR] += a * Zy[j + c * NC];
        }
    return finite_or(J, NR * NZ, 0.0);
}

/* lam^T dr/dz = lam^T r_z + (lam^T r_Z) Z_y (on y's columns): the Jacobian's transpose times lam, from the
 * sensitivities kept in the slot, without forming the Jacobian. */
WIDE EXPORT int condensed_vjp(const casadi_real** arg, casadi_real** res, casadi_int* iw, casadi_real* w, int mem) {
    INPUTS(NZ, 0.0)
    if (!res[0]) return 0;
    if (first(s, z, q)) return 1;
    const double *lam = given(arg[4]), *Zy = s->Zy, *rZ = s->rZ, *rz = s->rz;
    double* v = res[0];
    for (int c = 0; c < NZ; ++c) {
        double t = 0.0;
        for (int i = 0; i < NR; ++i) t += rz[i + c * NR] * lam[i];
        v[c] = t;
    }
    for (int j = 0; j < NC; ++j) {
        double a = 0.0;
        for (int k = RZ_START[j]; k < RZ_START[j + 1]; ++k) a += rZ[RZ_ROW[k] + j * NR] * lam[RZ_ROW[k]];
        if (a != 0.0)
            for (int c = 0; c < NY; ++c) v[c] += a * Zy[j + c * NC];
    }
    return finite_or(v, NZ, 0.0);
}

/* nu from G_Z^T nu = -r_Z^T lam. */
WIDE static void adjoint(Slot* s, const double* rZ, const double* lam, double* nu) {
    for (int j = 0; j < NC; ++j) {
        double t = 0.0;
        for (int k = RZ_START[j]; k < RZ_START[j + 1]; ++k) t -= rZ[RZ_ROW[k] + j * NR] * lam[RZ_ROW[k]];
        nu[j] = t;
    }
    lu_solve_transposed(s->LU, s->piv, nu, NC);
}

EXPORT int condensed_adjoint(const casadi_real** arg, casadi_real** res, casadi_int* iw, casadi_real* w, int mem) {
    INPUTS(NC, NAN)
    if (!res[0]) return 0;
    if (first(s, z, q)) return 1;
    adjoint(s, s->rZ, given(arg[4]), res[0]);
    return 0;
}

WIDE EXPORT int condensed_hessian(const casadi_real** arg, casadi_real** res, casadi_int* iw, casadi_real* w, int mem) {
    INPUTS(NZ * NZ, 0.0)
    /* row-major scratch (the inner loops over W's NY columns contiguous): Zt = Z_y^T, HWt = (Hf W)^T's rows, M = W^T Hf W */
    static _Thread_local double nu[NC], Hf[NW * NW], Zt[NC * NY], HWt[NW * NY], M[NY * NY];
    if (!res[0]) return 0;
    const double* lam = given(arg[4]);
    if (first(s, z, q)) return 1;
    const double* Zy = s->Zy;
    adjoint(s, s->rZ, lam, nu);
    const double* a[5] = {s->Z, z, q, lam, nu};
    double* r[1] = {Hf};
    if (cond_second(a, r, iw_, w_, 0)) return 1;
    for (int j = 0; j < NC; ++j)
        for (int c = 0; c < NY; ++c) Zt[j * NY + c] = Zy[j + c * NC];
    for (int i = 0; i < NW; ++i) /* HW = Hf W */
        for (int c = 0; c < NY; ++c) HWt[i * NY + c] = Hf[i + (NC + c) * NW];
    for (int j = 0; j < NC; ++j) /* Hf is sparse: the points' states are coupled only through T and u */
        for (int k = HF_START[j]; k < HF_START[j + 1]; ++k) {
            int i = HF_ROW[k];
            double h = Hf[i + j * NW];
            for (int c = 0; c < NY; ++c) HWt[i * NY + c] += h * Zt[j * NY + c];
        }
    for (int b = 0; b < NY; ++b) { /* M = W^T HW, each entry summed over the points' states in order */
        double* m = M + b * NY;
        for (int c = 0; c < NY; ++c) m[c] = HWt[(NC + b) * NY + c];
        for (int j = 0; j < NC; ++j) {
            double t = Zt[j * NY + b];
            for (int c = 0; c < NY; ++c) m[c] += t * HWt[j * NY + c];
        }
    }
    double* H = res[0];
    memset(H, 0, sizeof(double) * NZ * NZ);
    for (int c = 0; c < NY; ++c) /* symmetric: the mean of M and its transpose */
        for (int b = 0; b <= c; ++b) H[b + c * NZ] = H[c + b * NZ] = 0.5 * (M[b * NY + c] + M[c * NY + b]);
    return finite_or(H, NZ * NZ, 0.0);
}

/* CasADi's external-function interface of the six functions: their inputs (z, q, Zg, slot[, lam]) and
 * outputs, all dense. */
static const casadi_int* dense(casadi_int rows, casadi_int cols) {
    static _Thread_local casadi_int buffers[16][3 + NZ + 1 + NR * NZ + NZ * NZ];
    static _Thread_local int used = 0;
    for (int b = 0; b < used; ++b)
        if (buffers[b][0] == rows && buffers[b][1] == cols) return buffers[b];
    casadi_int* sp = buffers[used++];
    sp[0] = rows;
    sp[1] = cols;
    for (casadi_int c = 0; c <= cols; ++c) sp[2 + c] = c * rows;
    for (casadi_int c = 0; c < cols; ++c)
        for (casadi_int r = 0; r < rows; ++r) sp[2 + cols + 1 + c * rows + r] = r;
    return sp;
}

static const casadi_int* input_sparsity(casadi_int i) {
    switch (i) {
        case 0: return dense(NZ, 1);
        case 1: return dense(NQ, 1);
        case 2: return dense(NC, 1);
        case 3: return dense(1, 1);
        case 4: return dense(NR, 1);
        default: return 0;
    }
}

static int work(casadi_int* sz_arg, casadi_int* sz_res, casadi_int* sz_iw, casadi_int* sz_w) {
    if (sz_arg) *sz_arg = 5;
    if (sz_res) *sz_res = 1;
    if (sz_iw) *sz_iw = 0;
    if (sz_w) *sz_w = 0;
    return 0;
}

#define INTERFACE(name, inputs, rows, cols)                                                              \
    EXPORT casadi_int name##_n_in(void) { return inputs; }                                                 \
    EXPORT casadi_int name##_n_out(void) { return 1; }                                                     \
    EXPORT const casadi_int* name##_sparsity_in(casadi_int i) { return i < inputs ? input_sparsity(i) : 0; } \
    EXPORT const casadi_int* name##_sparsity_out(casadi_int i) { return i == 0 ? dense(rows, cols) : 0; }  \
    EXPORT int name##_work(casadi_int* a, casadi_int* r, casadi_int* iw, casadi_int* w) { return work(a, r, iw, w); }

INTERFACE(condensed_value, 4, NR, 1)
INTERFACE(condensed_root, 4, NC, 1)
INTERFACE(condensed_jacobian, 4, NR, NZ)
INTERFACE(condensed_adjoint, 5, NC, 1)
INTERFACE(condensed_vjp, 5, NZ, 1)
INTERFACE(condensed_hessian, 5, NZ, NZ)
