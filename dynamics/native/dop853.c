/*
 * dop853.c - the lowering's explicit Runge-Kutta driver: Hairer's DOP853 with its 7th-order dense output.
 *
 * One call integrates x' = f(x, u, p) over consecutive pieces of constant drum acceleration u, writes the
 * state (by dense output) and the model outputs y(x, u, p) at every requested output time, and stops
 * early at the first terminal event, a function g(x) crossing zero from above.
 *
 * The method is DOP853 of E. Hairer, S. P. Norsett and G. Wanner, "Solving Ordinary Differential
 * Equations I: Nonstiff Problems", 2nd ed., Springer 1993, sec. II.5 and II.10: an explicit embedded
 * Runge-Kutta pair of order 8 with 12 stages (the 13th, f at the new point, is the next step's first),
 * the error estimate that combines the 5th- and 3rd-order embedded solutions, the step-size limits of
 * the Fortran code (safety 0.9, the step may shrink to 1/3 and grow 6-fold, no growth right after a
 * rejection), its starting step (hinit), and its dense output of order 7, which costs three more
 * evaluations of f in each step that contains an output time or an event.  The coefficients are those
 * of Hairer's dop853.f (they are also scipy's dop853_coefficients.py, which the tests compare with).
 *
 * One departure from dop853.f: the step size of an accepted step is chosen by Soderlind's H211b digital
 * filter (b = 4; G. Soderlind, "Digital filters in adaptive time-stepping", ACM TOMS 29, 2003),
 *     h_next = h * safety * err^(-1/4k) * err_previous^(-1/4k) * (h / h_previous)^(-1/4),  k = 8,
 * instead of the elementary h_next = h * safety * err^(-1/k).  The lowering's 15 Hz outrigger mode keeps
 * the steps near DOP853's stability boundary, where the elementary controller oscillates: the filter
 * rejects about 90 steps of 1600 instead of 480 and needs 13-15 % fewer evaluations of f at the same
 * accuracy (bench/README.md).  A rejected step shrinks as in dop853.f.
 *
 * The model functions are CasADi-generated C (casadi.CodeGenerator) in another shared library; the
 * caller passes their addresses and work arrays.  Everything here is re-entrant: no global state.
 *
 * At a piece boundary where u changes the integrator restarts: f is evaluated again at the same state
 * with the new u (the step size of the last step is kept as the first guess).  Steps never cross a
 * piece boundary.
 *
 * Events: an event is either affine, g = g0 + c.x (the span angle: no function call), or one entry of
 * a CasADi function g(x, p).  Their signs are sampled at every output time and at every step's end;
 * where an event goes from > 0 to <= 0 between two samples its zero is located on the dense output
 * by the Illinois variant of regula falsi, and the earliest zero ends the run: the outputs before it,
 * then the event's point, are written.
 */
#include <float.h>
#include <math.h>
#include <stddef.h>
#include <string.h>

#define MAX_STATE 32      /* largest state dimension supported (the lowering model has 10) */
#define MAX_EVENTS 16     /* most terminal events in one run */
#define STAGES 12         /* stages of the 8th-order step */
#define ALL_STAGES 16     /* with f at the new point and the three stages of the dense output */
#define MAX_OUTPUTS 64    /* most model outputs */

/* Return codes, mirrored in dynamics/dop853.py. */
#define OK 0
#define TOO_MANY_STEPS 1
#define STEP_TOO_SMALL 2
#define MODEL_FAILED 3
#define BAD_ARGUMENTS 4
#define ROWS_FULL 5       /* the output rows are full: continue from res->t_end, x_end with another call */

/* Compiled with -fvisibility=hidden (dynamics/ccache.py): only the driver's entry point is exported. */
#if defined(__GNUC__)
#define EXPORT __attribute__((visibility("default")))
#else
#define EXPORT
#endif

typedef long long casadi_int;  /* CasADi's default casadi_int */
typedef int (*casadi_function)(const double **arg, double **res, casadi_int *iw, double *w, int mem);

/* A CasADi-generated function and its work arrays (sizes from its _work function, allocated by the caller). */
typedef struct {
    casadi_function eval;
    casadi_int *iw;
    double *w;
} function;

typedef struct {
    function rhs;          /* (x, u, p) -> xdot */
    function outputs;      /* (x, u, p) -> y */
    function events;       /* (x, p) -> g of the non-affine events; eval NULL when there are none */
    int n_state, n_outputs;
    const double *p;       /* the parameter vector */
} model;

/* The step-size controller's state, carried from one call to the next when a run is continued. */
typedef struct {
    double h;              /* the next step size to try [s]; <= 0 at a run's start: Hairer's starting step */
    double h_previous;     /* the last accepted step's size (H211b's memory; <= 0: none yet) */
    double err_previous;   /* ... and its error norm */
    int after_rejection;   /* the last step tried was rejected: the next one may not grow */
} stepper;

typedef struct {
    double rtol, atol;     /* error tolerances: |err_i| <= atol + rtol * max(|x_i|, |x_new_i|) */
    stepper start;         /* the controller's state at the call's start */
    long max_steps;        /* step attempts allowed in this call */
} options;

typedef struct {
    long n_written;        /* rows appended by this call */
    int event;             /* index of the event that ended the run, -1: none */
    double t_end;          /* time reached (x_end's): the event's, the last piece's end, or where it stopped */
    stepper next;          /* the controller's state there, to continue the run with another call */
    long steps, rejected, rhs_evaluations;
} result;

/* Where the rows go (the caller's arrays): times, drum accelerations, states (rows of n_state) and outputs
 * (n_outputs rows of stride capacity); rows are appended from row `written` on. */
typedef struct {
    long capacity, written;
    double *t, *u, *x, *y;
} rows;

/* The DOP853 tableau: nodes C, stage weights A (row 12 are the weights of the 8th-order solution, B),
 * rows 13-15 the extra stages of the dense output. */
static const double C[ALL_STAGES] = {
    0.0, 0.526001519587677318785587544488e-01, 0.789002279381515978178381316732e-01,
    0.118350341907227396726757197510, 0.281649658092772603273242802490, 0.333333333333333333333333333333,
    0.25, 0.307692307692307692307692307692, 0.651282051282051282051282051282, 0.6,
    0.857142857142857142857142857142, 1.0, 1.0, 0.1, 0.2, 0.777777777777777777777777777778};

static const double A[ALL_STAGES][ALL_STAGES] = {
    {0.0},
    {5.26001519587677318785587544488e-2},
    {1.97250569845378994544595329183e-2, 5.91751709536136983633785987549e-2},
    {2.95875854768068491816892993775e-2, 0.0, 8.87627564304205475450678981324e-2},
    {2.41365134159266685502369798665e-1, 0.0, -8.84549479328286085344864962717e-1,
     9.24834003261792003115737966543e-1},
    {3.7037037037037037037037037037e-2, 0.0, 0.0, 1.70828608729473871279604482173e-1,
     1.25467687566822425016691814123e-1},
    {3.7109375e-2, 0.0, 0.0, 1.70252211019544039314978060272e-1, 6.02165389804559606850219397283e-2,
     -1.7578125e-2},
    {3.70920001185047927108779319836e-2, 0.0, 0.0, 1.70383925712239993810214054705e-1,
     1.07262030446373284651809199168e-1, -1.53194377486244017527936158236e-2,
     8.27378916381402288758473766002e-3},
    {6.24110958716075717114429577812e-1, 0.0, 0.0, -3.36089262944694129406857109825,
     -8.68219346841726006818189891453e-1, 2.75920996994467083049415600797e1,
     2.01540675504778934086186788979e1, -4.34898841810699588477366255144e1},
    {4.77662536438264365890433908527e-1, 0.0, 0.0, -2.48811461997166764192642586468,
     -5.90290826836842996371446475743e-1, 2.12300514481811942347288949897e1,
     1.52792336328824235832596922938e1, -3.32882109689848629194453265587e1,
     -2.03312017085086261358222928593e-2},
    {-9.3714243008598732571704021658e-1, 0.0, 0.0, 5.18637242884406370830023853209,
     1.09143734899672957818500254654, -8.14978701074692612513997267357,
     -1.85200656599969598641566180701e1, 2.27394870993505042818970056734e1,
     2.49360555267965238987089396762, -3.0467644718982195003823669022},
    {2.27331014751653820792359768449, 0.0, 0.0, -1.05344954667372501984066689879e1,
     -2.00087205822486249909675718444, -1.79589318631187989172765950534e1,
     2.79488845294199600508499808837e1, -2.85899827713502369474065508674,
     -8.87285693353062954433549289258, 1.23605671757943030647266201528e1,
     6.43392746015763530355970484046e-1},
    {5.42937341165687622380535766363e-2, 0.0, 0.0, 0.0, 0.0, 4.45031289275240888144113950566,
     1.89151789931450038304281599044, -5.8012039600105847814672114227, 3.1116436695781989440891606237e-1,
     -1.52160949662516078556178806805e-1, 2.01365400804030348374776537501e-1,
     4.47106157277725905176885569043e-2},
    {5.61675022830479523392909219681e-2, 0.0, 0.0, 0.0, 0.0, 0.0, 2.53500210216624811088794765333e-1,
     -2.46239037470802489917441475441e-1, -1.24191423263816360469010140626e-1,
     1.5329179827876569731206322685e-1, 8.20105229563468988491666602057e-3,
     7.56789766054569976138603589584e-3, -8.298e-3},
    {3.18346481635021405060768473261e-2, 0.0, 0.0, 0.0, 0.0, 2.83009096723667755288322961402e-2,
     5.35419883074385676223797384372e-2, -5.49237485713909884646569340306e-2, 0.0, 0.0,
     -1.08347328697249322858509316994e-4, 3.82571090835658412954920192323e-4,
     -3.40465008687404560802977114492e-4, 1.41312443674632500278074618366e-1},
    {-4.28896301583791923408573538692e-1, 0.0, 0.0, 0.0, 0.0, -4.69762141536116384314449447206,
     7.68342119606259904184240953878, 4.06898981839711007970213554331, 3.56727187455281109270669543021e-1,
     0.0, 0.0, 0.0, -1.39902416515901462129418009734e-3, 2.9475147891527723389556272149,
     -9.15095847217987001081870187138},
};

/* The 5th-order error estimate: err5 = h * sum E5[i] k_i. */
static const double E5[STAGES] = {
    0.1312004499419488073250102996e-1, 0.0, 0.0, 0.0, 0.0, -0.1225156446376204440720569753e+1,
    -0.4957589496572501915214079952, 0.1664377182454986536961530415e+1, -0.3503288487499736816886487290,
    0.3341791187130174790297318841, 0.8192320648511571246570742613e-1, -0.2235530786388629525884427845e-1};

/* The 3rd-order error estimate: err3 = h * (sum B[i] k_i - BHH1 k_0 - BHH2 k_8 - BHH3 k_11). */
static const double BHH1 = 0.244094488188976377952755905512;
static const double BHH2 = 0.733846688281611857341361741547;
static const double BHH3 = 0.220588235294117647058823529412e-1;

/* The dense output's last four coefficient vectors: h * sum D[j][i] k_i, i over all 16 stages. */
static const double D[4][ALL_STAGES] = {
    {-0.84289382761090128651353491142e+1, 0.0, 0.0, 0.0, 0.0, 0.56671495351937776962531783590,
     -0.30689499459498916912797304727e+1, 0.23846676565120698287728149680e+1,
     0.21170345824450282767155149946e+1, -0.87139158377797299206789907490,
     0.22404374302607882758541771650e+1, 0.63157877876946881815570249290,
     -0.88990336451333310820698117400e-1, 0.18148505520854727256656404962e+2,
     -0.91946323924783554000451984436e+1, -0.44360363875948939664310572000e+1},
    {0.10427508642579134603413151009e+2, 0.0, 0.0, 0.0, 0.0, 0.24228349177525818288430175319e+3,
     0.16520045171727028198505394887e+3, -0.37454675472269020279518312152e+3,
     -0.22113666853125306036270938578e+2, 0.77334326684722638389603898808e+1,
     -0.30674084731089398182061213626e+2, -0.93321305264302278729567221706e+1,
     0.15697238121770843886131091075e+2, -0.31139403219565177677282850411e+2,
     -0.93529243588444783865713862664e+1, 0.35816841486394083752465898540e+2},
    {0.19985053242002433820987653617e+2, 0.0, 0.0, 0.0, 0.0, -0.38703730874935176555105901742e+3,
     -0.18917813819516756882830838328e+3, 0.52780815920542364900561016686e+3,
     -0.11573902539959630126141871134e+2, 0.68812326946963000169666922661e+1,
     -0.10006050966910838403183860980e+1, 0.77771377980534432092869265740,
     -0.27782057523535084065932004339e+1, -0.60196695231264120758267380846e+2,
     0.84320405506677161018159903784e+2, 0.11992291136182789328035130030e+2},
    {-0.25693933462703749003312586129e+2, 0.0, 0.0, 0.0, 0.0, -0.15418974869023643374053993627e+3,
     -0.23152937917604549567536039109e+3, 0.35763911791061412378285349910e+3,
     0.93405324183624310003907691704e+2, -0.37458323136451633156875139351e+2,
     0.10409964950896230045147246184e+3, 0.29840293426660503123344363579e+2,
     -0.43533456590011143754432175058e+2, 0.96324553959188282948394950600e+2,
     -0.39177261675615439165231486172e+2, -0.14972683625798562581422125276e+3},
};

/* Step-size control: the limits of dop853.f (a factor of 1/3 to 6, safety 0.9) and the exponents of the
 * H211b filter for a method of order 8 (see the top of the file). */
#define SAFETY 0.9
#define SHRINK_MOST 0.333
#define GROW_MOST 6.0
#define ERROR_EXPONENT (1.0 / 32.0)   /* 1 / (b k), b = 4, k = 8 */
#define RATIO_EXPONENT 0.25           /* 1 / b */

/* The run's working state. */
typedef struct {
    const model *m;
    int n;
    double u;                       /* drum acceleration of the current piece */
    double k[ALL_STAGES][MAX_STATE]; /* stage derivatives */
    double dense[8][MAX_STATE];     /* dense output coefficients of the last accepted step */
    double t_old, h_old, t_new;     /* the current step: its start, size and end */
    int dense_ready;                /* dense holds the current step's coefficients */
    const double *x_old, *x_new;    /* the current step's end points */
    long evaluations;
} run;

static int rhs(run *r, const double *x, double *xdot) {
    const double *arg[3] = {x, &r->u, r->m->p};
    double *res[1] = {xdot};
    r->evaluations++;
    if (r->m->rhs.eval(arg, res, r->m->rhs.iw, r->m->rhs.w, 0) != 0) return MODEL_FAILED;
    for (int i = 0; i < r->n; i++)
        if (!isfinite(xdot[i])) return MODEL_FAILED;
    return OK;
}

/* The error norm of dop853.f for the step from x to x_new with stages k (a step is accepted when <= 1). */
static double error_norm(const run *r, const double *x, const double *x_new, double h, const options *o) {
    double err5 = 0.0, err3 = 0.0;
    for (int i = 0; i < r->n; i++) {
        double scale = o->atol + o->rtol * fmax(fabs(x[i]), fabs(x_new[i]));
        double e5 = 0.0, b = 0.0;
        for (int s = 0; s < STAGES; s++) {
            e5 += E5[s] * r->k[s][i];
            b += A[STAGES][s] * r->k[s][i];
        }
        double e3 = b - BHH1 * r->k[0][i] - BHH2 * r->k[8][i] - BHH3 * r->k[11][i];
        err5 += (e5 / scale) * (e5 / scale);
        err3 += (e3 / scale) * (e3 / scale);
    }
    double denominator = err5 + 0.01 * err3;
    if (denominator <= 0.0) return 0.0;
    return fabs(h) * err5 / sqrt(denominator * r->n);  /* NaN when the stages are not finite */
}

/* Hairer's starting step for a method of order 8 (dop853.f, hinit); k[0] holds f(x). */
static int starting_step(run *r, const double *x, double h_max, const options *o, double *h) {
    double f_norm = 0.0, x_norm = 0.0, x1[MAX_STATE], f1[MAX_STATE];
    for (int i = 0; i < r->n; i++) {
        double scale = o->atol + o->rtol * fabs(x[i]);
        f_norm += (r->k[0][i] / scale) * (r->k[0][i] / scale);
        x_norm += (x[i] / scale) * (x[i] / scale);
    }
    double h0 = (f_norm <= 1e-10 || x_norm <= 1e-10) ? 1e-6 : 0.01 * sqrt(x_norm / f_norm);
    h0 = fmin(h0, h_max);
    for (int i = 0; i < r->n; i++) x1[i] = x[i] + h0 * r->k[0][i];
    int status = rhs(r, x1, f1);
    if (status != OK) return status;
    double second = 0.0;
    for (int i = 0; i < r->n; i++) {
        double scale = o->atol + o->rtol * fabs(x[i]);
        second += ((f1[i] - r->k[0][i]) / scale) * ((f1[i] - r->k[0][i]) / scale);
    }
    second = sqrt(second) / h0;
    double largest = fmax(fabs(second), sqrt(f_norm));
    double h1 = largest <= 1e-15 ? fmax(1e-6, h0 * 1e-3) : pow(0.01 / largest, 1.0 / 8.0);
    *h = fmin(fmin(100.0 * h0, h1), h_max);
    return OK;
}

/* One attempted step of size h from (t, x), k[0] = f(x): stages, the new point, f there (k[12]). */
static int attempt(run *r, const double *x, double h, double *x_new) {
    double stage[MAX_STATE];
    for (int s = 1; s <= STAGES; s++) {
        for (int i = 0; i < r->n; i++) {
            double sum = 0.0;
            for (int j = 0; j < s; j++) sum += A[s][j] * r->k[j][i];
            stage[i] = x[i] + h * sum;
        }
        if (s == STAGES) memcpy(x_new, stage, sizeof(double) * r->n);
        int status = rhs(r, stage, r->k[s]);
        if (status != OK) return status;
    }
    return OK;
}

/* The dense output of the accepted step (t_old, x_old) -> x_new of size h_old: three more stages, then the
 * coefficients; done once per step, and only for a step that needs it. */
static int ensure_dense(run *r) {
    double stage[MAX_STATE], h = r->h_old;
    const double *x = r->x_old, *x_new = r->x_new;
    if (r->dense_ready) return OK;
    for (int s = STAGES + 1; s < ALL_STAGES; s++) {
        for (int i = 0; i < r->n; i++) {
            double sum = 0.0;
            for (int j = 0; j < s; j++) sum += A[s][j] * r->k[j][i];
            stage[i] = x[i] + h * sum;
        }
        int status = rhs(r, stage, r->k[s]);
        if (status != OK) return status;
    }
    for (int i = 0; i < r->n; i++) {
        double step = x_new[i] - x[i];
        double spline = h * r->k[0][i] - step;
        r->dense[0][i] = x[i];
        r->dense[1][i] = step;
        r->dense[2][i] = spline;
        r->dense[3][i] = step - h * r->k[STAGES][i] - spline;
        for (int j = 0; j < 4; j++) {
            double sum = 0.0;
            for (int s = 0; s < ALL_STAGES; s++) sum += D[j][s] * r->k[s][i];
            r->dense[4 + j][i] = h * sum;
        }
    }
    r->dense_ready = 1;
    return OK;
}

/* The state at time t within the current step (dop853.f, contd8); the step's end is x_new itself. */
static int dense_state(run *r, double t, double *x) {
    if (t >= r->t_new) {
        memcpy(x, r->x_new, sizeof(double) * r->n);
        return OK;
    }
    int status = ensure_dense(r);
    if (status != OK) return status;
    double s = (t - r->t_old) / r->h_old, s1 = 1.0 - s;
    for (int i = 0; i < r->n; i++) {
        const double (*c)[MAX_STATE] = r->dense;
        x[i] = c[0][i] + s * (c[1][i] + s1 * (c[2][i] + s * (c[3][i] + s1 * (c[4][i] + s * (c[5][i]
               + s1 * (c[6][i] + s * c[7][i]))))));
    }
    return OK;
}

/* Values of every event at state x: the affine ones (g0 + c.x), then those of the compiled function. */
static int event_values(const run *r, int n_affine, const double *c, const double *g0, int n_general,
                        const double *x, double *g) {
    for (int e = 0; e < n_affine; e++) {
        double sum = g0[e];
        for (int i = 0; i < r->n; i++) sum += c[e * r->n + i] * x[i];
        g[e] = sum;
    }
    if (n_general > 0) {
        const double *arg[2] = {x, r->m->p};
        double *res[1] = {g + n_affine};
        if (r->m->events.eval(arg, res, r->m->events.iw, r->m->events.w, 0) != 0) return MODEL_FAILED;
    }
    return OK;
}

/* Append a row: time, drum acceleration, state and the outputs y(x, u, p). */
static int write_row(const run *r, rows *out, double t, const double *x) {
    double y[MAX_OUTPUTS];
    const double *arg[3] = {x, &r->u, r->m->p};
    double *res[1] = {y};
    long i = out->written++;
    out->t[i] = t;
    out->u[i] = r->u;
    memcpy(out->x + i * r->n, x, sizeof(double) * r->n);
    if (r->m->outputs.eval(arg, res, r->m->outputs.iw, r->m->outputs.w, 0) != 0) return MODEL_FAILED;
    for (int j = 0; j < r->m->n_outputs; j++) out->y[j * out->capacity + i] = y[j];
    return OK;
}

/* The zero of event e between times a (g > 0) and b (g <= 0) within the last step: Illinois regula falsi. */
static int locate(run *r, int e, int n_affine, const double *c, const double *g0, int n_general,
                  double a, double ga, double b, double gb, double *t_zero) {
    double g[MAX_EVENTS], x[MAX_STATE];
    int side = 0;
    double tolerance = 4.0 * DBL_EPSILON * fmax(fabs(a), fabs(b)) + 1e-14;
    for (int iteration = 0; iteration < 100 && b - a > tolerance; iteration++) {
        double t = b - gb * (b - a) / (gb - ga);
        if (!(t > a && t < b)) t = 0.5 * (a + b);
        int status = dense_state(r, t, x);
        if (status == OK) status = event_values(r, n_affine, c, g0, n_general, x, g);
        if (status != OK) return status;
        if (g[e] > 0.0) {
            a = t; ga = g[e];
            if (side == -1) gb *= 0.5;  /* Illinois: halve the stale end's value */
            side = -1;
        } else {
            b = t; gb = g[e];
            if (side == 1) ga *= 0.5;
            side = 1;
        }
    }
    *t_zero = b;  /* the side where the event has happened (g <= 0) */
    return OK;
}

/* The events of a run and the sign of each at the last sample. */
typedef struct {
    int n_affine, n_general;
    const double *c, *g0;
    double previous[MAX_EVENTS];
    double t_previous;
} watch;

/*
 * Sample the events at time ts in the last accepted step (state x_at there).  If one has crossed zero
 * since the previous sample, locate the earliest zero, append its row, put its state in x_end and return
 * 1; else remember the values and return 0.  Negative: an error code.
 */
static int sample_events(run *r, watch *ev, double ts, const double *x_at, rows *out, result *res,
                         double *x_end) {
    int n_events = ev->n_affine + ev->n_general, first = -1, status;
    double g[MAX_EVENTS], t_first = ts;
    if (n_events == 0) return 0;
    if ((status = event_values(r, ev->n_affine, ev->c, ev->g0, ev->n_general, x_at, g)) != OK) return -status;
    for (int e = 0; e < n_events; e++) {
        if (ev->previous[e] > 0.0 && g[e] <= 0.0) {
            double tz;
            status = locate(r, e, ev->n_affine, ev->c, ev->g0, ev->n_general, ev->t_previous, ev->previous[e],
                            ts, g[e], &tz);
            if (status != OK) return -status;
            if (first < 0 || tz < t_first) { first = e; t_first = tz; }
        }
    }
    if (first < 0) {
        memcpy(ev->previous, g, sizeof(double) * n_events);
        ev->t_previous = ts;
        return 0;
    }
    if (t_first >= ts) memcpy(x_end, x_at, sizeof(double) * r->n);
    else if ((status = dense_state(r, t_first, x_end)) != OK) return -status;
    if ((status = write_row(r, out, t_first, x_end)) != OK) return -status;
    res->event = first;
    res->t_end = t_first;
    return 1;
}

/*
 * Integrate from (t0, x0) over the pieces [t0, piece_end[0]], [piece_end[0], piece_end[1]], ... with
 * drum acceleration piece_u[j] on piece j, appending a row at each output time t_out[i] (n_out,
 * increasing, within [t0, piece_end[n_pieces - 1]]; a time equal to a piece's end belongs to that piece)
 * to `out`: its time, the piece's acceleration, the state and the outputs.  The events are the n_affine affine ones (rows of event_c, event_g0), then the n_general
 * entries of the model's events function; the first to cross zero from above ends the run with its row.
 * Returns OK or an error code; x_end receives the state at res->t_end.  ROWS_FULL: the rows of the next
 * step would not fit; that step is not taken, and another call from (t_end, x_end) with the controller's
 * state res->next continues the run exactly as one call would (one evaluation of f more).
 */
EXPORT int tmm3m_dop853(const model *m, const options *o, double t0, const double *x0, int n_pieces,
                        const double *piece_end, const double *piece_u, long n_out, const double *t_out,
                        int n_affine, const double *event_c, const double *event_g0, int n_general,
                        rows *out, double *x_end, result *res) {
    run r;
    watch ev = {n_affine, n_general, event_c, event_g0, {0.0}, t0};
    long first_row = out->written;
    double x[MAX_STATE], x_new[MAX_STATE], x_at[MAX_STATE];
    double t = t0, h = o->start.h, h_previous = o->start.h_previous, err_previous = o->start.err_previous;
    long next_out = 0, attempts = 0;
    int piece = 0, status = OK, restart = 1, rejected_last = o->start.after_rejection, hit;

    memset(&r, 0, sizeof r);
    res->n_written = 0;
    res->event = -1;
    res->t_end = t0;
    res->next = o->start;
    res->steps = res->rejected = res->rhs_evaluations = 0;
    if (m->n_state < 1 || m->n_state > MAX_STATE || m->n_outputs > MAX_OUTPUTS
        || n_affine < 0 || n_general < 0 || n_affine + n_general > MAX_EVENTS
        || (n_general > 0 && m->events.eval == NULL) || n_pieces < 1 || out->written < 0
        || !(o->rtol > 0.0) || !(o->atol > 0.0))
        return BAD_ARGUMENTS;
    r.m = m;
    r.n = m->n_state;
    memcpy(x, x0, sizeof(double) * r.n);
    while (piece < n_pieces - 1 && piece_end[piece] <= t0) piece++;
    r.u = piece_u[piece];

    for (; next_out < n_out && t_out[next_out] <= t0; next_out++) {
        if (out->written + 2 > out->capacity) { status = ROWS_FULL; goto done; }
        if ((status = write_row(&r, out, t_out[next_out], x)) != OK) goto done;
    }
    if ((status = event_values(&r, n_affine, event_c, event_g0, n_general, x, ev.previous)) != OK) goto done;

    while (t < piece_end[n_pieces - 1]) {
        double t_stop = piece_end[piece];
        if (t >= t_stop) {  /* the next piece: restart if its acceleration differs */
            piece++;
            if (piece_u[piece] != r.u) {
                r.u = piece_u[piece];
                restart = 1;
            }
            continue;
        }
        if (restart) {
            if ((status = rhs(&r, x, r.k[0])) != OK) goto done;
            if (!(h > 0.0) && (status = starting_step(&r, x, t_stop - t, o, &h)) != OK) goto done;
            restart = 0;
        }
        if (++attempts > o->max_steps) { status = TOO_MANY_STEPS; goto done; }
        if (t + 1.01 * h >= t_stop) h = t_stop - t;  /* land on the piece's end rather than leave a sliver */
        if (h < 10.0 * DBL_EPSILON * fmax(fabs(t), 1.0)) { status = STEP_TOO_SMALL; goto done; }
        status = attempt(&r, x, h, x_new);
        double err = status == OK ? error_norm(&r, x, x_new, h, o) : NAN;
        if (status != OK && status != MODEL_FAILED) goto done;
        status = OK;
        if (!(err <= 1.0)) {  /* rejected; also when f failed or was not finite inside the step */
            h *= isfinite(err) ? fmax(SHRINK_MOST, SAFETY * pow(err, -1.0 / 8.0)) : SHRINK_MOST;
            rejected_last = 1;
            res->rejected++;
            continue;
        }
        double t_new = h == t_stop - t ? t_stop : t + h;
        long rows_needed = 1;  /* the step's output rows, and an event's */
        while (next_out + rows_needed - 1 < n_out && t_out[next_out + rows_needed - 1] <= t_new) rows_needed++;
        if (out->written + rows_needed > out->capacity) { status = ROWS_FULL; goto done; }
        res->steps++;

        /* Outputs and events in (t, t_new]: sample at each output time, then at the step's end (unless
         * that was an output time).  The dense output is prepared when a sample needs it. */
        r.t_old = t;
        r.h_old = h;
        r.t_new = t_new;
        r.x_old = x;
        r.x_new = x_new;
        r.dense_ready = 0;
        for (double t_sampled = t;;) {
            int at_output = next_out < n_out && t_out[next_out] <= t_new;
            double ts = at_output ? t_out[next_out] : t_new;
            if (!at_output && t_sampled >= t_new) break;
            if ((status = dense_state(&r, ts, x_at)) != OK) goto done;
            hit = sample_events(&r, &ev, ts, x_at, out, res, x_end);
            if (hit < 0) { status = -hit; goto done; }
            if (hit > 0) goto done;
            t_sampled = ts;
            if (!at_output) break;
            if ((status = write_row(&r, out, ts, x_at)) != OK) goto done;
            next_out++;
        }

        /* accept: the next step starts from the new point with f there (FSAL) */
        memcpy(x, x_new, sizeof(double) * r.n);
        memcpy(r.k[0], r.k[STAGES], sizeof(double) * r.n);
        t = t_new;
        double err_now = fmax(err, 1e-10);  /* an exact step: grow as far as allowed */
        double factor = SAFETY * pow(err_now, -ERROR_EXPONENT);
        if (h_previous > 0.0)
            factor *= pow(err_previous, -ERROR_EXPONENT) * pow(h / h_previous, -RATIO_EXPONENT);
        factor = fmin(GROW_MOST, fmax(SHRINK_MOST, factor));
        if (rejected_last) factor = fmin(factor, 1.0);
        rejected_last = 0;
        h_previous = h;
        err_previous = err_now;
        h *= factor;
    }

done:
    if (res->event < 0) {
        res->t_end = t;
        memcpy(x_end, x, sizeof(double) * r.n);
    }
    res->n_written = out->written - first_row;
    res->next.h = h;
    res->next.h_previous = h_previous;
    res->next.err_previous = err_previous;
    res->next.after_rejection = rejected_last;
    res->rhs_evaluations = r.evaluations;
    return status;
}
