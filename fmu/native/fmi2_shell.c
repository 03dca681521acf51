/*
 * fmi2_shell.c - the FMI 2.0 co-simulation interface of an FMU built by fmu/builder.py, over the variable table the
 * builder generates (<model>_variables.h: value references, start values, ranges, roles, messages).
 *
 * The FMU's own C file includes its variable table, defines model_state (what its FMU state holds besides the
 * variables) and model_work (scratch memory), includes this file, and then defines the two hooks:
 *
 *     static fmi2Status model_initialise(component *c);                 the calculated values (the start, the
 *                                                                       outputs) of the values set: in the
 *                                                                       initialisation mode when first got after
 *                                                                       a change, and leaving it
 *     static fmi2Status model_step(component *c, double t, double h);   one communication step from t (the
 *                                                                       importer's communication point)
 *
 * Everything an FMU state is (the variables, the inputs' derivatives, the time, the phase, model_state) is in
 * component.d, which get/set FMU state copy and serialisation writes as bytes: no pointers inside.
 *
 * A parameter or an input is refused (fmi2Error, the message naming it, its unit and range, as the Python
 * toolkit's ValidationError does) when it is not finite or outside its range, or when it may not be set now (a
 * fixed parameter after the initialisation).  The importer may give the first time derivative of a Real input
 * (fmi2SetRealInputDerivatives, canInterpolateInputs): it holds for the next step only, 0 otherwise.
 */
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

#define AT_LEAST_ONE(n) ((n) > 0 ? (n) : 1)
#define SERIAL_MAGIC 0x464d5553u  /* "FMUS" */
#define TIME_TOLERANCE 1e-9       /* relative (to 1 s at least): a doStep's point this close to the FMU's time is it */

enum phase { INSTANTIATED, INITIALISATION, STEPPING, TERMINATED, FAILED };

typedef struct {
    double real[AT_LEAST_ONE(N_REAL)];
    double real_derivative[AT_LEAST_ONE(N_REAL)];  /* the inputs' first derivatives over the next step */
    int integer[AT_LEAST_ONE(N_INTEGER)];
    fmi2Boolean boolean[AT_LEAST_ONE(N_BOOLEAN)];
    double time;
    int phase;
    int stale;  /* a value was set since the calculated values were (model_initialise) */
    model_state m;
} fmu_data;

typedef struct component {
    fmi2CallbackFunctions callbacks;
    char name[256];
    int logging;
    fmu_data d;
    model_work w;
} component;

static fmi2Status model_initialise(component *c);
static fmi2Status model_step(component *c, double t, double h);
static fmi2Status calculated(component *c);

/* A message to the importer's logger: errors and warnings always, the rest when debug logging is on.  The text
 * is passed as the message itself (importers that format it would read a % as a directive: none is written). */
static void log_message(component *c, fmi2Status status, const char *category, const char *format, ...) {
    char text[1024];
    va_list args;
    if (c->callbacks.logger == NULL || (status < fmi2Warning && !c->logging)) return;
    va_start(args, format);
    vsnprintf(text, sizeof text, format, args);
    va_end(args);
    c->callbacks.logger(c->callbacks.componentEnvironment, c->name, status, category, text);
}

static fmi2Status fail(component *c, const char *format, const char *detail) {
    log_message(c, fmi2Error, "logStatusError", format, detail);
    return fmi2Error;
}

static void set_starts(component *c) {
    memset(&c->d, 0, sizeof c->d);
    for (int i = 0; i < N_REAL; i++) c->d.real[i] = REAL_START[i];
#if N_INTEGER > 0
    for (int i = 0; i < N_INTEGER; i++) c->d.integer[i] = (int)INTEGER_START[i];
#endif
#if N_BOOLEAN > 0
    for (int i = 0; i < N_BOOLEAN; i++) c->d.boolean[i] = BOOLEAN_START[i] != 0.0;
#endif
    c->d.phase = INSTANTIATED;
    c->d.stale = 1;
}

/* Whether a variable of this role may be set in the current phase; else the error is logged. */
static int settable(component *c, char role, const char *allowed) {
    int before = c->d.phase == INSTANTIATED || c->d.phase == INITIALISATION;
    if ((role == 'p' && before) || ((role == 't' || role == 'i') && (before || c->d.phase == STEPPING))) return 1;
    log_message(c, fmi2Error, "logStatusError", "%s: %s", allowed,
                role == 'p' ? "a fixed parameter, set before the initialisation ends only"
                            : "not settable (calculated by the FMU), or the FMU is terminated");
    return 0;
}

/* Whether a value is within its range (as dynamics.validated checks a quantity); else the error is logged. */
static int in_range(component *c, double value, double low, double high, char low_open, char infinite,
                    const char *allowed) {
    if (isnan(value) || (isinf(value) && !infinite)) {
        log_message(c, fmi2Error, "logStatusError", "%s: got %g, which is not finite", allowed, value);
        return 0;
    }
    if (!((low_open ? value > low : value >= low) && value <= high)) {
        log_message(c, fmi2Error, "logStatusError", "%s: got %.17g, outside the allowed range", allowed, value);
        return 0;
    }
    return 1;
}

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component instance, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
    (void)nCategories; (void)categories;
    ((component *)instance)->logging = loggingOn;
    return fmi2OK;
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn) {
    component *c;
    (void)fmuResourceLocation; (void)visible;
    c = calloc(1, sizeof *c);
    if (c == NULL) return NULL;
    if (functions != NULL) c->callbacks = *functions;
    snprintf(c->name, sizeof c->name, "%s", instanceName ? instanceName : MODEL_IDENTIFIER);
    c->logging = loggingOn;
    if (fmuType != fmi2CoSimulation || fmuGUID == NULL || strcmp(fmuGUID, MODEL_GUID) != 0) {
        log_message(c, fmi2Error, "logStatusError", "%s", fmuType != fmi2CoSimulation
                    ? MODEL_IDENTIFIER " is a co-simulation FMU only"
                    : "the GUID is not this binary's (" MODEL_GUID "): a modelDescription.xml of another build");
        free(c);
        return NULL;
    }
    set_starts(c);
    return c;
}

void fmi2FreeInstance(fmi2Component instance) { free(instance); }

fmi2Status fmi2SetupExperiment(fmi2Component instance, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    component *c = instance;
    (void)toleranceDefined; (void)tolerance; (void)stopTimeDefined; (void)stopTime;
    if (c->d.phase != INSTANTIATED) return fail(c, "%s", "fmi2SetupExperiment: only before the initialisation");
    c->d.time = startTime;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component instance) {
    component *c = instance;
    if (c->d.phase != INSTANTIATED) return fail(c, "%s", "fmi2EnterInitializationMode: not after instantiation");
    c->d.phase = INITIALISATION;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component instance) {
    component *c = instance;
    fmi2Status status;
    if (c->d.phase != INITIALISATION) return fail(c, "%s", "fmi2ExitInitializationMode: not in initialisation");
    status = calculated(c);
    c->d.phase = status == fmi2OK ? STEPPING : FAILED;
    return status;
}

/* In the initialisation mode, the calculated values (the start, the outputs: the InitialUnknowns) of the values set
 * so far, when first asked for after a change and at its end; the values set are checked against their ranges. */
static fmi2Status calculated(component *c) {
    fmi2Status status;
    if (c->d.phase != INITIALISATION || !c->d.stale) return fmi2OK;
    for (int i = 0; i < N_REAL; i++)
        if ((REAL_ROLE[i] == 'p' || REAL_ROLE[i] == 't' || REAL_ROLE[i] == 'i')
            && !in_range(c, c->d.real[i], REAL_LOW[i], REAL_HIGH[i], REAL_LOW_OPEN[i], REAL_INFINITE[i],
                         REAL_ALLOWED[i]))
            return fmi2Error;
#if N_INTEGER > 0
    for (int i = 0; i < N_INTEGER; i++)
        if ((INTEGER_ROLE[i] == 'p' || INTEGER_ROLE[i] == 't' || INTEGER_ROLE[i] == 'i')
            && !in_range(c, c->d.integer[i], INTEGER_LOW[i], INTEGER_HIGH[i], INTEGER_LOW_OPEN[i],
                         0, INTEGER_ALLOWED[i]))
            return fmi2Error;
#endif
    status = model_initialise(c);
    if (status == fmi2OK) c->d.stale = 0;
    return status;
}

fmi2Status fmi2Terminate(fmi2Component instance) {
    ((component *)instance)->d.phase = TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component instance) {
    set_starts(instance);
    return fmi2OK;
}

fmi2Status fmi2GetReal(fmi2Component instance, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[]) {
    component *c = instance;
    if (calculated(c) != fmi2OK) return fmi2Error;
    for (size_t k = 0; k < nvr; k++) {
        if (vr[k] >= N_REAL) return fail(c, "%s", "fmi2GetReal: unknown value reference");
        value[k] = c->d.real[vr[k]];
    }
    return fmi2OK;
}

fmi2Status fmi2GetInteger(fmi2Component instance, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[]) {
    component *c = instance;
    if (calculated(c) != fmi2OK) return fmi2Error;
    for (size_t k = 0; k < nvr; k++) {
        if (vr[k] >= N_INTEGER) return fail(c, "%s", "fmi2GetInteger: unknown value reference");
        value[k] = c->d.integer[vr[k]];
    }
    return fmi2OK;
}

fmi2Status fmi2GetBoolean(fmi2Component instance, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[]) {
    component *c = instance;
    if (calculated(c) != fmi2OK) return fmi2Error;
    for (size_t k = 0; k < nvr; k++) {
        if (vr[k] >= N_BOOLEAN) return fail(c, "%s", "fmi2GetBoolean: unknown value reference");
        value[k] = c->d.boolean[vr[k]];
    }
    return fmi2OK;
}

fmi2Status fmi2GetString(fmi2Component instance, const fmi2ValueReference vr[], size_t nvr, fmi2String value[]) {
    (void)vr; (void)value;
    return nvr == 0 ? fmi2OK : fail(instance, "%s", "fmi2GetString: the FMU has no String variables");
}

fmi2Status fmi2SetReal(fmi2Component instance, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[]) {
    component *c = instance;
    for (size_t k = 0; k < nvr; k++) {
        if (vr[k] >= N_REAL) return fail(c, "%s", "fmi2SetReal: unknown value reference");
        if (!settable(c, REAL_ROLE[vr[k]], REAL_ALLOWED[vr[k]])
            || !in_range(c, value[k], REAL_LOW[vr[k]], REAL_HIGH[vr[k]], REAL_LOW_OPEN[vr[k]], REAL_INFINITE[vr[k]],
                         REAL_ALLOWED[vr[k]]))
            return fmi2Error;
        c->d.real[vr[k]] = value[k];
        c->d.stale = 1;
    }
    return fmi2OK;
}

fmi2Status fmi2SetInteger(fmi2Component instance, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Integer value[]) {
    component *c = instance;
    for (size_t k = 0; k < nvr; k++) {
        if (vr[k] >= N_INTEGER) return fail(c, "%s", "fmi2SetInteger: unknown value reference");
#if N_INTEGER > 0
        if (!settable(c, INTEGER_ROLE[vr[k]], INTEGER_ALLOWED[vr[k]])
            || !in_range(c, value[k], INTEGER_LOW[vr[k]], INTEGER_HIGH[vr[k]], INTEGER_LOW_OPEN[vr[k]],
                         0, INTEGER_ALLOWED[vr[k]]))
            return fmi2Error;
        c->d.integer[vr[k]] = value[k];
        c->d.stale = 1;
#endif
    }
    return fmi2OK;
}

fmi2Status fmi2SetBoolean(fmi2Component instance, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Boolean value[]) {
    component *c = instance;
    for (size_t k = 0; k < nvr; k++) {
        if (vr[k] >= N_BOOLEAN) return fail(c, "%s", "fmi2SetBoolean: unknown value reference");
#if N_BOOLEAN > 0
        if (!settable(c, BOOLEAN_ROLE[vr[k]], BOOLEAN_ALLOWED[vr[k]])) return fmi2Error;
        c->d.boolean[vr[k]] = value[k] != fmi2False;
        c->d.stale = 1;
#endif
    }
    return fmi2OK;
}

fmi2Status fmi2SetString(fmi2Component instance, const fmi2ValueReference vr[], size_t nvr,
                         const fmi2String value[]) {
    (void)vr; (void)value;
    return nvr == 0 ? fmi2OK : fail(instance, "%s", "fmi2SetString: the FMU has no String variables");
}

fmi2Status fmi2GetFMUstate(fmi2Component instance, fmi2FMUstate *state) {
    if (*state == NULL && (*state = malloc(sizeof(fmu_data))) == NULL)
        return fail(instance, "%s", "fmi2GetFMUstate: out of memory");
    memcpy(*state, &((component *)instance)->d, sizeof(fmu_data));
    return fmi2OK;
}

fmi2Status fmi2SetFMUstate(fmi2Component instance, fmi2FMUstate state) {
    if (state == NULL) return fail(instance, "%s", "fmi2SetFMUstate: no state given");
    memcpy(&((component *)instance)->d, state, sizeof(fmu_data));
    return fmi2OK;
}

fmi2Status fmi2FreeFMUstate(fmi2Component instance, fmi2FMUstate *state) {
    (void)instance;
    free(*state);
    *state = NULL;
    return fmi2OK;
}

/* A serialised state: a magic number, the size of the state (another build's would differ), the state's bytes. */
fmi2Status fmi2SerializedFMUstateSize(fmi2Component instance, fmi2FMUstate state, size_t *size) {
    (void)instance; (void)state;
    *size = 2 * sizeof(unsigned) + sizeof(fmu_data);
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component instance, fmi2FMUstate state, fmi2Byte serialized[], size_t size) {
    unsigned header[2] = {SERIAL_MAGIC, (unsigned)sizeof(fmu_data)};
    if (size < sizeof header + sizeof(fmu_data)) return fail(instance, "%s", "fmi2SerializeFMUstate: too small");
    memcpy(serialized, header, sizeof header);
    memcpy(serialized + sizeof header, state, sizeof(fmu_data));
    return fmi2OK;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component instance, const fmi2Byte serialized[], size_t size,
                                   fmi2FMUstate *state) {
    unsigned header[2];
    if (size != sizeof header + sizeof(fmu_data))
        return fail(instance, "%s", "fmi2DeSerializeFMUstate: not a state of this FMU (its size differs)");
    memcpy(header, serialized, sizeof header);
    if (header[0] != SERIAL_MAGIC || header[1] != sizeof(fmu_data))
        return fail(instance, "%s", "fmi2DeSerializeFMUstate: not a state of this FMU");
    if (*state == NULL && (*state = malloc(sizeof(fmu_data))) == NULL)
        return fail(instance, "%s", "fmi2DeSerializeFMUstate: out of memory");
    memcpy(*state, serialized + sizeof header, sizeof(fmu_data));
    return fmi2OK;
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component instance, const fmi2ValueReference vUnknown_ref[],
                                        size_t nUnknown, const fmi2ValueReference vKnown_ref[], size_t nKnown,
                                        const fmi2Real dvKnown[], fmi2Real dvUnknown[]) {
    (void)vUnknown_ref; (void)nUnknown; (void)vKnown_ref; (void)nKnown; (void)dvKnown; (void)dvUnknown;
    return fail(instance, "%s", "fmi2GetDirectionalDerivative: not provided (providesDirectionalDerivative false)");
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component instance, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    component *c = instance;
    for (size_t k = 0; k < nvr; k++) {
        if (vr[k] >= N_REAL || REAL_ROLE[vr[k]] != 'i')
            return fail(c, "%s", "fmi2SetRealInputDerivatives: not a Real input");
        if (order[k] != 1) {
            if (order[k] > 1) continue;  /* higher orders are not used: the input is linear over a step */
            return fail(c, "%s", "fmi2SetRealInputDerivatives: the order must be 1 or more");
        }
        if (!isfinite(value[k])) return fail(c, "%s: its derivative is not finite", REAL_ALLOWED[vr[k]]);
        c->d.real_derivative[vr[k]] = value[k];
    }
    return fmi2OK;
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component instance, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[]) {
    (void)vr; (void)order; (void)value;
    return nvr == 0 ? fmi2OK : fail(instance, "%s", "fmi2GetRealOutputDerivatives: maxOutputDerivativeOrder is 0");
}

fmi2Status fmi2DoStep(fmi2Component instance, fmi2Real currentCommunicationPoint, fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    component *c = instance;
    fmi2Status status;
    char at[128];
    (void)noSetFMUStatePriorToCurrentPoint;
    if (c->d.phase != STEPPING) return fail(c, "%s", "fmi2DoStep: not initialised, terminated or failed");
    if (!(communicationStepSize >= 0.0) || !isfinite(communicationStepSize))
        return fail(c, "%s", "fmi2DoStep: the communication step must be >= 0");
    if (fabs(currentCommunicationPoint - c->d.time) > TIME_TOLERANCE * fmax(1.0, fabs(c->d.time))) {
        snprintf(at, sizeof at, "fmi2DoStep: from t = %.17g s, but the FMU is at t = %.17g s",
                 currentCommunicationPoint, c->d.time);
        return fail(c, "%s", at);
    }
    status = model_step(c, currentCommunicationPoint, communicationStepSize);
    if (status != fmi2OK) {
        c->d.phase = FAILED;
        return status;
    }
    c->d.time = currentCommunicationPoint + communicationStepSize;
    memset(c->d.real_derivative, 0, sizeof c->d.real_derivative);
    return fmi2OK;
}

fmi2Status fmi2CancelStep(fmi2Component instance) {
    return fail(instance, "%s", "fmi2CancelStep: the FMU steps synchronously, there is nothing to cancel");
}

fmi2Status fmi2GetStatus(fmi2Component instance, const fmi2StatusKind s, fmi2Status *value) {
    (void)instance; (void)s; (void)value;
    return fmi2Discard;
}

fmi2Status fmi2GetRealStatus(fmi2Component instance, const fmi2StatusKind s, fmi2Real *value) {
    if (s != fmi2LastSuccessfulTime) return fmi2Discard;
    *value = ((component *)instance)->d.time;
    return fmi2OK;
}

fmi2Status fmi2GetIntegerStatus(fmi2Component instance, const fmi2StatusKind s, fmi2Integer *value) {
    (void)instance; (void)s; (void)value;
    return fmi2Discard;
}

fmi2Status fmi2GetBooleanStatus(fmi2Component instance, const fmi2StatusKind s, fmi2Boolean *value) {
    (void)instance; (void)s; (void)value;
    return fmi2Discard;
}

fmi2Status fmi2GetStringStatus(fmi2Component instance, const fmi2StatusKind s, fmi2String *value) {
    (void)instance; (void)s; (void)value;
    return fmi2Discard;
}
