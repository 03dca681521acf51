/*
 * closed_loop.c - the automation's tick loop in C: what controllers/loop.py ClosedLoop.run does in Python, tick
 * for tick and bit for bit (controllers/compiled_loop.py drives it and builds the same LoopResult).
 *
 * It is compiled in one translation unit after dynamics/native/dop853.c (controllers/compiled_loop.py joins the
 * two texts), whose types (function, model, options, stepper, result, rows) and entry tmm3m_dop853 it uses: a
 * sample is integrated by the very driver the Python runner calls, with the same options and the stepper's state
 * carried from sample to sample.
 *
 * Every tick: the plant's true signals (a CasADi-generated function), each instrument's reading (its own sample
 * clock, noise from an array of standard normals pre-drawn by Python in the order the instruments consume them,
 * quantisation rounding half to even, its faults in time order, the delay queue, sample-and-hold and the fresh
 * flag: controllers/instruments.py Instrument.read and controllers/faults.py Fault.apply), the readings packed
 * (controllers/safety.py reading_vector), optionally an estimator's step (the EKF's generated step: its estimate
 * gives the transmission ratio the command is turned into engine rpm with), the safety layer's generated supervisor
 * (the readings the law gets: a lost instrument's substitute in a degraded mode), the controller's generated law on
 * them, the safety layer's generated function (its flags that rise are logged), the drive command and the actuator's drum
 * acceleration (controllers/actuators.py Actuator.plant_rad_s2), then DOP853 over the sample (dynamics/dop853.py
 * follow_law: a wind series' mean over the sample set in the parameters first).
 *
 * A run is entered in segments: tmm3m_loop_prestart ticks the pre-start window (the drum held, the safety layer
 * alone), tmm3m_loop_run the lowering's ticks up to a time; every state lives in the caller's structures, so a run
 * returns to Python between segments (an NMPC's re-plan) and goes on exactly as one call would. A law whose config
 * changes from tick to tick (the NMPC's tracking law: its plan's values at each tick, computed by Python) takes
 * one row a tick, the segment as long as its rows; such a segment also ends on a tick that sets a safety latch
 * (landed, tripped) or leaves the nominal mode, so that Python's rules see it at the next tick (an NMPC's fallback
 * then takes the law's slot with a config of its own, estimated_ratio 0).
 *
 * A settled run ends before the horizon (controllers/loop.py SettledEnd, the Python runner's rule, operation for
 * operation): after the tick where the safety layer has latched (landed or tripped) and the drum has been at rest
 * (|speed| at most a fraction of the largest at a tick's end so far) for rest_s; the state says it has finished.
 */

#define MAX_ARGS 32          /* the most argument and result pointers a generated function asks for (sz_arg) */
#define MAX_FAULTS 8         /* faults of one instrument */
#define QUEUE 64             /* samples an instrument holds for its delay */
#define N_SLOTS 8            /* controllers/safety.py READING_INSTRUMENTS */
#define N_READINGS (3 * N_SLOTS)
#define MAX_INSTRUMENTS 16
#define MAX_MEMORY 1024      /* the controller's and the safety layer's memories with their outputs */
#define MAX_MEASURED 16      /* an estimator's measurements */
#define MAX_LATCHES 4        /* the safety layer's latches a segment may end on */

/* Status codes after dop853.c's (0-5). */
#define PART_FAILED 6        /* a generated function returned an error */
#define OUT_OF_NOISE 7       /* the pre-drawn normals ran out (a bug in their count) */
#define QUEUE_FULL 8         /* an instrument's delay queue overflowed */
#define RECORDS_FULL 9       /* the tick records, the log or the rows are full (a bug in their sizes) */

/* controllers/faults.py Fault.kind, as codes. */
#define HOLD 0               /* freeze, stuck: the last sample delivered before the fault */
#define DROPOUT 1
#define SPIKE 2
#define LOST_COUNTS 3

/* One instrument on one run: its figures, its faults (by start time) and its state. */
typedef struct {
    double sample_time_s, noise_std, resolution, delay_s;
    int n_faults;
    int kind[MAX_FAULTS];
    double start_s[MAX_FAULTS], magnitude[MAX_FAULTS];
    double next_sample_s;                   /* when it samples next on its own clock */
    int head, size;                         /* the delay queue, a ring: oldest at head */
    double queue_t[QUEUE], queue_v[QUEUE];
    int queue_ok[QUEUE];                    /* 0: the sample is no valid value (Python's None) */
    double delivered;                       /* the last sample delivered */
    int delivered_ok;
    double held[MAX_FAULTS];                /* what each fault holds */
    int held_ok[MAX_FAULTS];
    long faulty_samples[MAX_FAULTS];
    int shown;                              /* the queue's head has been shown already */
    double value;                           /* the last reading: its value, whether there is one, whether new */
    int ok, fresh;
} instrument;

/* The instruments read in one phase, in their noise order, and their shared noise. */
typedef struct {
    int n;
    instrument *at;
    const double *normals;                  /* standard normals, in the order they are consumed */
    long n_normals, next_normal;
    int slot[N_SLOTS];                      /* the instrument of each reading (READING_INSTRUMENTS), -1: not read */
} bank;

/* One value a tick, from power-on. */
typedef struct {
    long capacity, written;
    double *t_s, *readings, *supervised, *command, *safe, *drive;  /* readings, supervised: N_READINGS a tick */
} ticks;

/* The safety layer's log: the flags (positions in its memory, in log order) and each rise seen. */
typedef struct {
    int n_flags;
    const int *flag_at;
    long capacity, written;
    double *t_s;
    int *flag;
} events_log;

/* An optional estimator (the EKF's generated step (z, vec P, u, y, fresh, p, vec Q, vec R, delays_s) ->
 * [z+; vec P+]). */
typedef struct {
    function step;                          /* eval NULL: no estimator */
    int n_z;                                /* entries of z (its memory: [z; vec P], P column-major) */
    int n_measured;
    int measured[MAX_MEASURED];             /* the instrument of each measurement, -1: never read */
    const double *p;                        /* the model's parameters it runs on */
    const double *Q, *R;                    /* its tuning: the noise covariances, column-major (n_z², n_measured²) */
    const double *delays_s;                 /* and the instruments' delays [s] (n_measured) */
    int ratio_at;                           /* the transmission ratio's factor in z */
    double design_ratio;                    /* the ratio that factor scales */
} estimator;

/* What a lowering's ticks are made of (fixed over a run). */
typedef struct {
    const model *plant;                     /* the bound DOP853 model, p its extended parameter vector */
    const options *tolerances;              /* rtol, atol, max_steps; the stepper is the state's */
    function signals;                       /* (x, p) -> the instruments' true signals */
    const double *signal_p;
    function law;                           /* (t, readings, memory, config) -> [command, done, memory'] */
    const double *law_config;               /* the law's config; with law_rows > 0, one row of law_width a tick */
    long law_rows;                          /* 0: the same config every tick; else the segment's ticks, at most */
    int law_width;
    int n_law_memory;
    function safety;                        /* (t, readings, command, done, memory, config) -> [command, memory'] */
    const double *safety_config;
    int n_safety_memory;
    function supervisor;                    /* (t, readings, memory, config) -> the readings the law gets */
    estimator ekf;
    double tick_s, horizon_s, output_dt_s;
    long n_offsets;                         /* a whole sample's output grid, from its start */
    const double *offsets;
    double *t_out;                          /* scratch for a sample's output times (n_offsets + 2) */
    long n_knots;                           /* the wind series' integral (0: steady wind) */
    const double *knots, *integral;
    int wind_index, n_p;                    /* the wind's entry of p; entries of p before the parametric part */
    function parametric;                    /* p -> the parametric part of the extended vector */
    double *p;                              /* the extended vector (plant->p, writable) */
    int engine_path, speed_index;
    double design_ratio, plant_ratio, time_constant_s, top_rad_s, limit_rad_s2, brake_rad_s, rpm_to_rad_s;
    int n_latches;                          /* the safety layer's latches whose rise ends a segment (0: none) */
    int latch_at[MAX_LATCHES];              /* their positions in its memory */
    int n_end_latches;                      /* latch_at's first: one set ends a settled run (0: to the horizon) */
    double rest_s;                          /* how long the drum must have been at rest then [s] */
    double at_rest;                         /* at rest: |speed| <= at_rest x the largest so far */
    double not_before_s;                    /* a settled run ends no earlier [s] (its last fault's start + rest_s) */
    int estimated_ratio;                    /* 1: the command is turned into rpm with the estimator's ratio, 0:
                                               design_ratio (no estimator, or an NMPC's fallback in the slot) */
    double rpm_max;                         /* the engine-rpm setpoint's limit (ClosedLoop.setpoint_limit_rpm) */
} loop;

/* A lowering's state between segments. */
typedef struct {
    double t;                               /* the plant's time [s] */
    double x[MAX_STATE];
    stepper next;                           /* DOP853's controller to continue with (h 0: a new run) */
    double sent;                            /* the command last sent to the drive */
    double *memory;                         /* the law's, then the safety layer's */
    double *ekf_memory;                     /* the estimator's [z; vec P] */
    double ratio;                           /* the ratio the command is turned into rpm with (the estimator's) */
    long law_row;                           /* the law's config row of the next tick (law_rows > 0) */
    double top_speed;                       /* the largest |drum speed| at a tick's end so far [rad/s] */
    double rest_since;                      /* since when [s] the drum has been at rest (NAN: turning) */
    int finished;                           /* the run has settled: no more ticks */
} loop_state;

/* The pre-start window: the drum held, the safety layer alone on the interlock's instruments. */
typedef struct {
    function signals;
    const double *p;
    const double *states;                   /* one row of n_state a tick; stride 0: the same state throughout */
    long stride;
    const double *wind_m_s;                 /* the wind at each tick (NULL: the signals' own) */
    int wind_at;                            /* the anemometer's instrument */
    function safety;
    const double *safety_config;
    int n_safety_memory;
    long n_ticks;
    double tick_s;
} prestart;

static int call(const function *f, const double **arg, int n_in, double *out) {
    const double *a[MAX_ARGS] = {0};
    double *r[MAX_ARGS] = {0};
    memcpy(a, arg, sizeof(*a) * n_in);
    r[0] = out;
    return f->eval(a, r, f->iw, f->w, 0) != 0 ? PART_FAILED : OK;
}

/* The sample after the faults begun by t, in time order (Instrument._inject, Fault.apply). */
static void inject(instrument *s, double t, double *v, int *ok) {
    for (int k = 0; k < s->n_faults; k++) {
        if (t < s->start_s[k]) break;
        int first = s->faulty_samples[k] == 0;
        if (first) {
            s->held[k] = s->delivered;
            s->held_ok[k] = s->delivered_ok;
        }
        if (s->kind[k] == HOLD) {
            if (s->held_ok[k]) { *v = s->held[k]; *ok = 1; }
        } else if (s->kind[k] == DROPOUT) {
            *ok = 0;
        } else if (s->kind[k] == SPIKE) {
            if (*ok && first) *v = *v + s->magnitude[k];
        } else if (*ok) {
            *v = *v - s->magnitude[k] * s->resolution;
        }
        if (!s->held_ok[k]) { s->held[k] = *v; s->held_ok[k] = *ok; }
        s->faulty_samples[k]++;
    }
}

/* The latest sample the controller sees at t (Instrument.read): its value, ok and fresh. */
static int read_instrument(instrument *s, bank *b, double t, double truth) {
    if (t >= s->next_sample_s - 1e-12) {
        double noise = 0.0, v;
        int ok = 1;
        if (s->noise_std > 0) {
            if (b->next_normal >= b->n_normals) return OUT_OF_NOISE;
            noise = 0.0 + s->noise_std * b->normals[b->next_normal++];  /* Generator.normal(0, s) */
        }
        v = truth + noise;
        if (s->resolution > 0) v = s->resolution * (nearbyint(v / s->resolution) + 0.0);  /* half to even, no -0 */
        inject(s, t, &v, &ok);
        s->delivered = v;
        s->delivered_ok = ok;
        if (s->size == QUEUE) return QUEUE_FULL;
        int tail = (s->head + s->size++) % QUEUE;
        s->queue_t[tail] = t;
        s->queue_v[tail] = v;
        s->queue_ok[tail] = ok;
        s->next_sample_s = fmax(s->next_sample_s + s->sample_time_s, t);
    }
    int seen = -1, arrived = 0;
    while (s->size > 0 && s->queue_t[s->head] <= t - s->delay_s + 1e-12) {
        seen = s->head;
        s->head = (s->head + 1) % QUEUE;
        s->size--;
        arrived++;
    }
    s->fresh = arrived > (s->shown ? 1 : 0);
    s->ok = 0;
    if (seen >= 0) {  /* the newest visible sample stays at the head for the ticks until the next arrives */
        s->head = seen;
        s->size++;
        s->shown = 1;
        s->value = s->queue_v[seen];
        s->ok = s->queue_ok[seen];
    }
    return OK;
}

static int read_all(bank *b, double t, const double *truth) {
    for (int i = 0; i < b->n; i++) {
        int status = read_instrument(&b->at[i], b, t, truth[i]);
        if (status != OK) return status;
    }
    return OK;
}

/* The readings vector (reading_vector): value, valid, fresh by slot; zeros where nothing valid is there. */
static void pack(const bank *b, double *vector) {
    for (int j = 0; j < N_SLOTS; j++) {
        const instrument *s = b->slot[j] >= 0 ? &b->at[b->slot[j]] : NULL;
        int valid = s != NULL && s->ok && isfinite(s->value);
        vector[3 * j] = valid ? s->value : 0.0;
        vector[3 * j + 1] = valid ? 1.0 : 0.0;
        vector[3 * j + 2] = valid && s->fresh ? 1.0 : 0.0;
    }
}

/* Record a tick; log the safety flags that rose from memory `before` to `after` (SafetyLayer._log). */
static int record(ticks *rec, events_log *log, double t, const double *vector, const double *supervised,
                  double command, double safe, double drive, const double *before, const double *after) {
    for (int f = 0; f < log->n_flags; f++) {
        int j = log->flag_at[f];
        if (after[j] > 0.5 && before[j] < 0.5) {
            if (log->written == log->capacity) return RECORDS_FULL;
            log->t_s[log->written] = t;
            log->flag[log->written++] = f;
        }
    }
    if (rec->written == rec->capacity) return RECORDS_FULL;
    long i = rec->written++;
    rec->t_s[i] = t;
    memcpy(rec->readings + N_READINGS * i, vector, sizeof(double) * N_READINGS);
    memcpy(rec->supervised + N_READINGS * i, supervised, sizeof(double) * N_READINGS);
    rec->command[i] = command;
    rec->safe[i] = safe;
    rec->drive[i] = drive;
    return OK;
}

/* Step the safety layer through the pre-start window (controllers/loop.py run_prestart). */
EXPORT int tmm3m_loop_prestart(const prestart *P, bank *b, double *memory, ticks *rec, events_log *log) {
    double truth[MAX_INSTRUMENTS], vector[N_READINGS], out[MAX_MEMORY], zero = 0.0;
    if (b->n > MAX_INSTRUMENTS || P->n_safety_memory + 1 > MAX_MEMORY) return BAD_ARGUMENTS;
    for (long k = 0; k < P->n_ticks; k++) {
        double t = (double)(k - P->n_ticks) * P->tick_s;
        const double *arg[6] = {P->states + k * P->stride, P->p};
        int status = call(&P->signals, arg, 2, truth);
        if (status != OK) return status;
        if (P->wind_m_s != NULL) truth[P->wind_at] = P->wind_m_s[k];
        if ((status = read_all(b, (double)k * P->tick_s, truth)) != OK) return status;  /* their clock from 0 */
        pack(b, vector);
        const double *safety_arg[6] = {&t, vector, &zero, &zero, memory, P->safety_config};
        if ((status = call(&P->safety, safety_arg, 6, out)) != OK) return status;
        if ((status = record(rec, log, t, vector, vector, 0.0, 0.0, 0.0, memory, out + 1)) != OK) return status;
        memcpy(memory, out + 1, sizeof(double) * P->n_safety_memory);
    }
    return OK;
}

/* The estimator's update on the tick's fresh readings after the command last sent (FilterInTheLoop.step; none
 * at t <= 0), then the ratio it believes (FilterInTheLoop.transmission_ratio). */
static int estimate(const loop *L, const bank *b, loop_state *s, double t) {
    const estimator *e = &L->ekf;
    double y[MAX_MEASURED], fresh[MAX_MEASURED], out[MAX_MEMORY];
    if (t > 0.0) {
        for (int k = 0; k < e->n_measured; k++) {
            const instrument *m = e->measured[k] >= 0 ? &b->at[e->measured[k]] : NULL;
            int use = m != NULL && m->ok && m->fresh && !isnan(m->value);
            y[k] = use ? m->value : 0.0;
            fresh[k] = use ? 1.0 : 0.0;
        }
        const double *arg[9] = {s->ekf_memory, s->ekf_memory + e->n_z, &s->sent, y, fresh, e->p, e->Q, e->R,
                                e->delays_s};
        int status = call(&e->step, arg, 9, out);
        if (status != OK) return status;
        memcpy(s->ekf_memory, out, sizeof(double) * (e->n_z + e->n_z * e->n_z));
    }
    double factor = s->ekf_memory[e->ratio_at];
    s->ratio = (isfinite(factor) && factor > 0.0 ? factor : 1.0) * e->design_ratio;
    return OK;
}

/* The drum's acceleration under the drive command over a tick, with the holding brake (Actuator.plant_rad_s2). */
static double drum_acceleration(const loop *L, double command, double speed) {
    if (command == 0.0 && fabs(speed) < L->brake_rad_s)
        return fmin(fmax(-speed / L->tick_s, -L->limit_rad_s2), L->limit_rad_s2);
    double target = L->engine_path ? command * L->rpm_to_rad_s / L->plant_ratio : command;
    return fmin(fmax((fmin(target, L->top_rad_s) - speed) / L->time_constant_s, -L->limit_rad_s2), L->limit_rad_s2);
}

/* np.interp(x, knots, values) for increasing knots, bit for bit. */
static double interp(double x, const double *knots, const double *values, long n) {
    if (x < knots[0]) return values[0];
    if (x >= knots[n - 1]) return values[n - 1];
    long lo = 0, hi = n - 1;  /* knots[lo] <= x < knots[hi] */
    while (hi - lo > 1) {
        long mid = (lo + hi) / 2;
        if (knots[mid] <= x) lo = mid; else hi = mid;
    }
    if (knots[lo] == x) return values[lo];
    double slope = (values[lo + 1] - values[lo]) / (knots[lo + 1] - knots[lo]);
    return slope * (x - knots[lo]) + values[lo];
}

/* One tick of the lowering from s->t: readings, estimator, law, safety layer, drive, DOP853 over the sample. */
static int tick(const loop *L, bank *b, loop_state *s, ticks *rec, events_log *log, rows *out) {
    double t = s->t, t_next = fmin(t + L->tick_s, L->horizon_s), truth[MAX_INSTRUMENTS], vector[N_READINGS];
    double supervised[N_READINGS];
    double law_out[MAX_MEMORY], safety_out[MAX_MEMORY], done, x_end[MAX_STATE];
    double *safety_memory = s->memory + L->n_law_memory;
    const double *arg[6] = {s->x, L->signal_p};
    int status = call(&L->signals, arg, 2, truth);
    if (status != OK || (status = read_all(b, t, truth)) != OK) return status;
    pack(b, vector);
    if (L->ekf.step.eval != NULL && (status = estimate(L, b, s, t)) != OK) return status;
    if (L->ekf.step.eval == NULL || !L->estimated_ratio) s->ratio = L->design_ratio;
    const double *config = L->law_rows > 0 ? L->law_config + s->law_row++ * L->law_width : L->law_config;
    const double *supervisor_arg[6] = {&t, vector, safety_memory, L->safety_config};
    if ((status = call(&L->supervisor, supervisor_arg, 4, supervised)) != OK) return status;
    const double *law_arg[6] = {&t, supervised, s->memory, config};
    if ((status = call(&L->law, law_arg, 4, law_out)) != OK) return status;
    done = law_out[1] > 0.5 ? 1.0 : 0.0;
    const double *safety_arg[6] = {&t, vector, law_out, &done, safety_memory, L->safety_config};
    if ((status = call(&L->safety, safety_arg, 6, safety_out)) != OK) return status;
    double safe = safety_out[0];
    double drive = L->engine_path ? fmin(safe * s->ratio / L->rpm_to_rad_s, L->rpm_max) : safe;
    s->sent = drive;
    if ((status = record(rec, log, t, vector, supervised, law_out[0], safe, drive, safety_memory, safety_out + 1))
        != OK)
        return status;
    memcpy(s->memory, law_out + 2, sizeof(double) * L->n_law_memory);
    memcpy(safety_memory, safety_out + 1, sizeof(double) * L->n_safety_memory);
    double u = drum_acceleration(L, drive, s->x[L->speed_index]);

    if (L->n_knots > 0) {  /* the wind held at the series' mean over the sample */
        L->p[L->wind_index] = (interp(t_next, L->knots, L->integral, L->n_knots)
                               - interp(t, L->knots, L->integral, L->n_knots)) / (t_next - t);
        const double *parametric_arg[1] = {L->p};
        if ((status = call(&L->parametric, parametric_arg, 1, L->p + L->n_p)) != OK) return status;
    }
    long n_out = 0;  /* the sample's output times (follow_law), its start only on the first */
    if (t_next == t + L->tick_s) {
        for (long i = 0; i < L->n_offsets; i++) L->t_out[n_out++] = t + L->offsets[i];
    } else {  /* output_grid([t, t_next], dt) */
        double length = t_next - t;
        long n_full = (long)floor(length / L->output_dt_s + 1e-9);
        long counts = n_full + (length - (double)n_full * L->output_dt_s > 1e-9);
        L->t_out[n_out++] = t;
        for (long k = 1; k <= counts; k++) L->t_out[n_out++] = fmin(t + (double)k * L->output_dt_s, t_next);
    }
    const double *t_out = t > 0.0 ? L->t_out + 1 : L->t_out;
    n_out -= t > 0.0;
    if (out->written + n_out + 1 > out->capacity) return RECORDS_FULL;
    options o = *L->tolerances;
    result r;
    o.start = s->next;
    status = tmm3m_dop853(L->plant, &o, t, s->x, 1, &t_next, &u, n_out, t_out, 0, NULL, NULL, 0, out, x_end, &r);
    if (status != OK) return status;
    memcpy(s->x, x_end, sizeof(double) * L->plant->n_state);
    s->t = t_next;
    s->next = r.next;
    return OK;
}

/* Whether a tick set one of the latches (its safety memory before, the state's after). */
static int latch_rose(const loop *L, const double *before, const loop_state *s) {
    const double *after = s->memory + L->n_law_memory;
    for (int i = 0; i < L->n_latches; i++)
        if (after[L->latch_at[i]] > 0.5 && before[L->latch_at[i]] < 0.5) return 1;
    return 0;
}

/* Whether the run's figures are complete after a tick (controllers/loop.py SettledEnd): a latch set, the drum
 * at rest for rest_s, and not before not_before_s. */
static int settled(const loop *L, loop_state *s) {
    const double *safety_memory = s->memory + L->n_law_memory;
    double speed = fabs(s->x[L->speed_index]);
    int latched = 0;
    s->top_speed = fmax(s->top_speed, speed);
    if (speed > L->at_rest * fmax(s->top_speed, 1e-12)) s->rest_since = NAN;
    else if (isnan(s->rest_since)) s->rest_since = s->t;
    for (int i = 0; i < L->n_end_latches; i++) latched = latched || safety_memory[L->latch_at[i]] > 0.5;
    return latched && s->t >= s->rest_since + L->rest_s && s->t >= L->not_before_s;
}

/* Tick the lowering from s->t while the tick's time is before until_s and the horizon (a segment [t, until_s)),
 * and while the law has config rows (law_rows > 0: one a tick); a tick that sets a latch ends the segment (the
 * caller's rules see it at the next tick, as a controller's step sees the safety layer the last tick left), a tick
 * after which the run has settled ends the run (n_end_latches > 0). */
EXPORT int tmm3m_loop_run(const loop *L, bank *b, loop_state *s, ticks *rec, events_log *log, rows *out,
                          double until_s) {
    double before[MAX_MEMORY];
    if (b->n > MAX_INSTRUMENTS || L->n_law_memory + 2 > MAX_MEMORY || L->n_safety_memory + 1 > MAX_MEMORY
        || L->plant->n_state > MAX_STATE || L->ekf.n_z + L->ekf.n_z * L->ekf.n_z > MAX_MEMORY
        || L->ekf.n_measured > MAX_MEASURED || L->n_latches > MAX_LATCHES || L->n_end_latches > MAX_LATCHES
        || L->law_rows < 0)
        return BAD_ARGUMENTS;
    while (!s->finished && s->t < L->horizon_s - 1e-12 && s->t < until_s - 1e-12
           && (L->law_rows == 0 || s->law_row < L->law_rows)) {
        if (L->n_latches > 0) memcpy(before, s->memory + L->n_law_memory, sizeof(double) * L->n_safety_memory);
        int status = tick(L, b, s, rec, log, out);
        if (status != OK) return status;
        if (L->n_end_latches > 0) s->finished = settled(L, s);
        if (latch_rose(L, before, s)) break;
    }
    return OK;
}
