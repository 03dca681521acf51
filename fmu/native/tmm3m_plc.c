/*
 * tmm3m_plc.c - the PLC (the angle law through the safety layer) as an FMI 2.0 co-simulation FMU (fmu/plc.py).
 *
 * The step is CasADi-generated C (tmm3m_plc_step.c: controllers.plc.plc_function of the angle law with its tables
 * in its config and of controllers.safety.safety_function): (t, readings, memory, config) -> [command; memory'].
 * One communication step is one tick: doStep(t, h) runs the tick at t on the readings set at t; the outputs are
 * its command and the safety layer's flags, held until the next tick.  h must be the tick, sample_time_s.
 */
#include "tmm3m_plc_variables.h"
#include "tmm3m_plc_tables.h"

#define TICK_TOLERANCE 1e-9  /* relative: a communication step this close to sample_time_s is a tick */

extern int PLC_STEP(const double **arg, double **res, long long *iw, double *w, int mem);

typedef struct {
    double memory[N_MEMORY_START];  /* the law's memory, then the safety layer's */
    double config[N_CONFIG_VR];     /* the law's config with its tables, then the safety layer's */
} model_state;

typedef struct {
    long long iw[WORK_IW];
    double w[WORK_W];
} model_work;

#include "fmi2_shell.c"

static void update_outputs(component *c, double command) {
    c->d.real[VR_drum_speed_command_rad_s] = command;
    c->d.real[VR_engine_rpm_command] = fmin(command * c->d.real[VR_design_transmission_ratio] / RPM_TO_RAD_S,
                                            c->d.real[VR_engine_rpm_max] * (1.0 + SETPOINT_ALLOWANCE));
    c->d.real[VR_landing_tolerance_rad] = c->d.m.memory[TOLERANCE_MEMORY[0]];
    for (int k = 0; k < N_FLAG_VR; k++) c->d.boolean[FLAG_VR[k]] = c->d.m.memory[FLAG_MEMORY[k]] > 0.5;
}

static fmi2Status model_initialise(component *c) {
    char text[256];
    for (int g = 0; g < N_GRID_FIRST; g++)  /* a table's rows have consecutive value references (fmu/plc.py) */
        for (int k = 1; k < GRID_ROWS[g]; k++)
            if (!(c->d.real[GRID_FIRST[g] + k] > c->d.real[GRID_FIRST[g] + k - 1])) {
                snprintf(text, sizeof text, "%s[%d] = %.17g after %s[%d] = %.17g: the table's points must increase",
                         GRID_NAME[g], k + 1, c->d.real[GRID_FIRST[g] + k], GRID_NAME[g], k,
                         c->d.real[GRID_FIRST[g] + k - 1]);
                return fail(c, "%s", text);
            }
    for (int i = 0; i < N_CONFIG_VR; i++) c->d.m.config[i] = c->d.real[CONFIG_VR[i]];
    memcpy(c->d.m.memory, MEMORY_START, sizeof MEMORY_START);
    /* the anemometer logger's readings before the window: the interlock's wind mean sums them with the window's */
    c->d.m.memory[WIND_LOG_MEMORY[0]] = c->d.real[VR_wind_log_mean_m_s] * c->d.integer[VR_wind_log_samples];
    c->d.m.memory[WIND_LOG_MEMORY[1]] = c->d.integer[VR_wind_log_samples];
    update_outputs(c, 0.0);
    return fmi2OK;
}

static fmi2Status model_step(component *c, double t, double h) {
    double readings[3 * N_READING_VR], out[1 + N_MEMORY_START], tick = c->d.real[VR_sample_time_s];
    const double *arg[SZ_ARG] = {&t, readings, c->d.m.memory, c->d.m.config};
    double *res[SZ_RES] = {out};
    char text[256];
    if (fabs(h - tick) > TICK_TOLERANCE * tick) {
        snprintf(text, sizeof text, "doStep: the PLC ticks every sample_time_s = %.17g s, got a communication step "
                 "of %.17g s", tick, h);
        return fail(c, "%s", text);
    }
    for (int k = 0; k < N_READING_VR; k++) {  /* as controllers.safety.reading_vector packs them */
        int valid = c->d.boolean[VALID_VR[k]] && isfinite(c->d.real[READING_VR[k]]);
        readings[3 * k] = valid ? c->d.real[READING_VR[k]] : 0.0;
        readings[3 * k + 1] = valid ? 1.0 : 0.0;
        readings[3 * k + 2] = valid && c->d.boolean[FRESH_VR[k]] ? 1.0 : 0.0;
    }
    if (PLC_STEP(arg, res, c->w.iw, c->w.w, 0) != 0) return fail(c, "%s", "the PLC's step failed");
    memcpy(c->d.m.memory, out + 1, sizeof c->d.m.memory);
    update_outputs(c, out[0]);
    return fmi2OK;
}
