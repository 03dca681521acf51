/*
 * tmm3m_bridge.c - the TMM-3M span lowering as an FMI 2.0 co-simulation FMU (fmu/bridge.py builds it).
 *
 * The plant is the project's model (CasADi-generated C in tmm3m_bridge_model.c: the right-hand side, the outputs
 * and the parameters' own subexpressions of dynamics.dop853.compiled_model, the static start's residual with its
 * Jacobian, the FMU's signals) integrated by the project's DOP853 driver (dop853.c, included here: one
 * translation unit) with the simulator's tolerances.
 *
 * Initialisation: the static start from the parameters (Newton on the start residual, as dynamics.equilibrium
 * solves it), the pre-stretch into the parameter vector, the chassis settled, the span at omega0_rad, the drum at
 * phi0 and at rest (or at the commanded speed for an ideal drive).
 *
 * A step from t to t + h: the drive gives the drum acceleration for the step (fmu/bridge.py DRIVE_KINDS), the wind
 * entry of the parameter vector is the wind input's mean over the step (with its derivative, if given), then one
 * call of the driver to t + h, its step-size controller carried from the step before.  The span's end (its
 * centroid line at end_centroid_angle_rad, affine in the state as the simulator's SPAN_HORIZONTAL) is located on
 * the dense output the first time it is crossed; the step then goes on to t + h.
 */
#include "tmm3m_bridge_variables.h"
#include "tmm3m_bridge_signals.h"
#include "dop853.c"

#define RPM_TO_RAD_S (2.0 * M_PI / 60.0)
#define START_ITERATIONS 1000   /* Newton iterations for the static start: CasADi newton's max_iter default */
#define START_STEP_TOL 1e-12    /* CasADi Newton's abstolStep */

typedef int (*generated)(const double **arg, double **res, long long *iw, double *w, int mem);
extern int MODEL_RHS(const double **arg, double **res, long long *iw, double *w, int mem);
extern int MODEL_OUTPUTS(const double **arg, double **res, long long *iw, double *w, int mem);
extern int MODEL_PARAMETRIC(const double **arg, double **res, long long *iw, double *w, int mem);
extern int MODEL_START(const double **arg, double **res, long long *iw, double *w, int mem);
extern int MODEL_SIGNALS(const double **arg, double **res, long long *iw, double *w, int mem);
extern int MODEL_SPAN_END(const double **arg, double **res, long long *iw, double *w, int mem);

typedef struct {
    double x[N_STATE];             /* the state, dynamics.STATE_NAMES */
    double p[N_EXTENDED];          /* [parameter vector with the pre-stretch; its parameter-only subexpressions] */
    double u;                      /* the drum acceleration of the last step [rad/s^2] */
    double span_end[N_STATE + 1];  /* the span's end g = g0 + c.x: c, then g0 */
    stepper next;                  /* DOP853's step-size controller, carried from step to step */
} model_state;

typedef struct {
    long long iw[WORK_IW];
    double w[WORK_W];
} model_work;

#include "fmi2_shell.c"

static double *r(component *c) { return c->d.real; }

static int call(component *c, generated f, const double **arg, double **res) {
    return f(arg, res, c->w.iw, c->w.w, 0);
}

static void update_parametric(component *c) {
    const double *arg[1] = {c->d.m.p};
    double *res[1] = {c->d.m.p + N_P};
    call(c, MODEL_PARAMETRIC, arg, res);
}

/* The outputs and locals at the current state, and the limit flags. */
static void update_signals(component *c) {
    double y[N_SIGNALS];
    const double *arg[3] = {c->d.m.x, &c->d.m.u, c->d.m.p};
    double *res[1] = {y};
    call(c, MODEL_SIGNALS, arg, res);
    for (int k = 0; k < N_SIGNALS; k++) r(c)[SIGNAL_VR[k]] = y[k];
    r(c)[VR_drum_acceleration_rad_s2] = c->d.m.u;
    c->d.boolean[VR_cable_slack] = r(c)[VR_tension_linear_N] < 0.0;
    c->d.boolean[VR_cable_over_tension] = r(c)[VR_cable_tension_N] > r(c)[VR_tension_max_N];
}

static double clip(double value, double limit) { return fmin(fmax(value, -limit), limit); }

/* controllers.actuators.Actuator.plant_rad_s2: the lag towards the command within the top speed and the limit;
 * once commanded to stop below the brake's speed, the holding brake stops the drum within the step. */
static double lagged(double command, double target, double omega, double tau, double top, double limit,
                     double brake, double h) {
    if (command == 0.0 && fabs(omega) < brake) return clip(-omega / h, limit);
    return clip((fmin(target, top) - omega) / tau, limit);
}

/* The drum acceleration over the next step of h; an ideal drive sets the drum speed to its command first. */
static double drive(component *c, double h) {
    double ratio = r(c)[VR_transmission_ratio], to_drum = RPM_TO_RAD_S / ratio;
    double *omega = &c->d.m.x[X_DRUM_SPEED];
    switch (c->d.integer[VR_drive_kind]) {
    case DRIVE_DRUM_SPEED:
        *omega = r(c)[VR_drum_speed_command_rad_s];
        return c->d.real_derivative[VR_drum_speed_command_rad_s];
    case DRIVE_ENGINE_RPM:
        *omega = r(c)[VR_engine_rpm_command] * to_drum;
        return c->d.real_derivative[VR_engine_rpm_command] * to_drum;
    case DRIVE_ENGINE_LAG:
        return lagged(r(c)[VR_engine_rpm_command], r(c)[VR_engine_rpm_command] * to_drum, *omega,
                      r(c)[VR_engine_time_constant_s], r(c)[VR_engine_rated_rpm] * to_drum,
                      r(c)[VR_engine_rpm_rate_max] * to_drum, r(c)[VR_brake_engage_rad_s], h);
    default:  /* DRIVE_HYDRAULIC_LAG */
        return lagged(r(c)[VR_drum_speed_command_rad_s], r(c)[VR_drum_speed_command_rad_s], *omega,
                      r(c)[VR_hydraulic_time_constant_s], r(c)[VR_engine_rated_rpm] * to_drum,
                      r(c)[VR_hydraulic_drum_accel_max_rad_s2], r(c)[VR_brake_engage_rad_s], h);
    }
}

/* Solve a (4 x 4, column-major) z = b in place by Gaussian elimination with partial pivoting; 0: singular. */
static int solve4(double a[16], double b[4]) {
    for (int k = 0; k < 4; k++) {
        int pivot = k;
        for (int i = k + 1; i < 4; i++)
            if (fabs(a[k * 4 + i]) > fabs(a[k * 4 + pivot])) pivot = i;
        if (!(fabs(a[k * 4 + pivot]) > 0.0)) return 0;
        for (int j = 0; j < 4; j++) {
            double t = a[j * 4 + k]; a[j * 4 + k] = a[j * 4 + pivot]; a[j * 4 + pivot] = t;
        }
        double t = b[k]; b[k] = b[pivot]; b[pivot] = t;
        for (int i = k + 1; i < 4; i++) {
            double factor = a[k * 4 + i] / a[k * 4 + k];
            for (int j = k; j < 4; j++) a[j * 4 + i] -= factor * a[j * 4 + k];
            b[i] -= factor * b[k];
        }
    }
    for (int i = 3; i >= 0; i--) {
        for (int j = i + 1; j < 4; j++) b[i] -= a[j * 4 + i] * b[j];
        b[i] /= a[i * 4 + i];
    }
    return 1;
}

/* The static start (dynamics.equilibrium.start_state): Newton on the scaled residual from its guess. */
static fmi2Status static_start(component *c, double z[4]) {
    double g[4], jac[16];
    const double *arg[2] = {z, c->d.m.p};
    double *res[2] = {g, jac};
    for (int iteration = 0; iteration < START_ITERATIONS; iteration++) {
        double largest = 0.0, step_largest = 0.0;
        call(c, MODEL_START, arg, res);
        for (int i = 0; i < 4; i++) largest = fmax(largest, fabs(g[i]));
        if (!isfinite(largest)) break;
        if (largest <= START_ABSTOL) return fmi2OK;
        if (!solve4(jac, g)) break;
        for (int i = 0; i < 4; i++) {
            z[i] -= g[i];
            step_largest = fmax(step_largest, fabs(g[i]));
        }
        if (step_largest <= START_STEP_TOL) {
            call(c, MODEL_START, arg, res);
            for (int i = 0; i < 3; i++)
                if (!(fabs(g[i]) <= CHASSIS_BALANCE)) return fmi2Error;
            return fmi2OK;
        }
    }
    return fmi2Error;
}

static fmi2Status model_initialise(component *c) {
    model_state *m = &c->d.m;
    double z[4] = {0.0, 0.0, 0.0, START_PRESTRETCH_GUESS};
    char text[256];
    if (r(c)[VR_omega0_rad] + r(c)[VR_gamma6] >= M_PI) {
        snprintf(text, sizeof text, "omega0_rad + gamma6 [rad], allowed < pi: got %g + %g = %.4f rad, at or past the "
                 "cable's dead centre (pi = 3.1416): the cable cannot hold the span at the start",
                 r(c)[VR_omega0_rad], r(c)[VR_gamma6], r(c)[VR_omega0_rad] + r(c)[VR_gamma6]);
        return fail(c, "%s", text);
    }
    for (int i = 0; i < N_PARAMETERS; i++) m->p[i] = r(c)[PARAMETER_VR[i]];
    m->p[N_PARAMETERS] = 0.0;  /* the pre-stretch, found with the start */
    if (static_start(c, z) != fmi2OK) {
        snprintf(text, sizeof text, "no static equilibrium found at omega0 = %g rad: Newton did not converge in %d "
                 "iterations (or the chassis rows did not balance)", r(c)[VR_omega0_rad], START_ITERATIONS);
        return fail(c, "%s", text);
    }
    m->p[N_PARAMETERS] = CONSISTENT_CABLE ? z[3] : 0.0;
    r(c)[VR_prestretch_m] = m->p[N_PARAMETERS];
    update_parametric(c);
    memset(m->x, 0, sizeof m->x);
    m->x[X_Q] = z[0];
    m->x[X_Y] = z[1];
    m->x[X_PHI] = z[2];
    m->x[X_OMEGA] = r(c)[VR_omega0_rad];
    m->x[X_DRUM_ANGLE] = r(c)[VR_phi0];
    {
        const double *arg[1] = {m->p};
        double *res[1] = {m->span_end};
        call(c, MODEL_SPAN_END, arg, res);
    }
    m->u = 0.0;
    if (c->d.integer[VR_drive_kind] == DRIVE_DRUM_SPEED || c->d.integer[VR_drive_kind] == DRIVE_ENGINE_RPM)
        drive(c, 1.0);  /* the drum at its commanded speed from the start, as the simulator's tables */
    memset(&m->next, 0, sizeof m->next);
    r(c)[VR_span_horizontal_time_s] = -1.0;
    c->d.boolean[VR_span_horizontal] = fmi2False;
    update_signals(c);
    return fmi2OK;
}

static double span_above_end(const model_state *m) {
    double g = m->span_end[N_STATE];
    for (int i = 0; i < N_STATE; i++) g += m->span_end[i] * m->x[i];
    return g;
}

/* One call of the driver from t over [t, t_end] at acceleration u; the span's end watched if asked. */
static fmi2Status integrate(component *c, double t, double t_end, int watch_end, result *res) {
    model_state *m = &c->d.m;
    double t_row[2], u_row[2], x_row[2 * N_STATE], y_row[2 * N_MODEL_OUTPUTS], x_end[N_STATE];
    model plant = {{MODEL_RHS, c->w.iw, c->w.w}, {MODEL_OUTPUTS, c->w.iw, c->w.w}, {NULL, NULL, NULL},
                   N_STATE, N_MODEL_OUTPUTS, m->p};
    options o = {RTOL, ATOL, m->next, MAX_STEPS};
    rows out = {2, 0, t_row, u_row, x_row, y_row};
    char text[256];
    int status = tmm3m_dop853(&plant, &o, t, m->x, 1, &t_end, &m->u, 0, NULL, watch_end ? 1 : 0, m->span_end,
                              m->span_end + N_STATE, 0, &out, x_end, res);
    if (status != OK) {
        snprintf(text, sizeof text, "the integrator failed: DOP853 stopped at t = %.6g s, status %d (1: too many "
                 "steps, 2: the step size fell below round-off, 3: the model is not finite)", res->t_end, status);
        return fail(c, "%s", text);
    }
    memcpy(m->x, x_end, sizeof x_end);
    m->next = res->next;
    return fmi2OK;
}

static fmi2Status model_step(component *c, double t, double h) {
    model_state *m = &c->d.m;
    double wind = r(c)[VR_wind_speed_m_s] + 0.5 * h * c->d.real_derivative[VR_wind_speed_m_s];
    result res;
    if (h <= 0.0) return fmi2OK;
    m->u = drive(c, h);
    if (m->p[PARAMETER_WIND] != wind) {  /* the wind's entry of p: its mean over the step */
        m->p[PARAMETER_WIND] = wind;
        update_parametric(c);
    }
    int watch = !c->d.boolean[VR_span_horizontal] && span_above_end(m) > 0.0;
    if (integrate(c, t, t + h, watch, &res) != fmi2OK) return fmi2Error;
    if (res.event == 0) {
        c->d.boolean[VR_span_horizontal] = fmi2True;
        r(c)[VR_span_horizontal_time_s] = res.t_end;
        if (res.t_end < t + h && integrate(c, res.t_end, t + h, 0, &res) != fmi2OK) return fmi2Error;
    }
    update_signals(c);
    return fmi2OK;
}
