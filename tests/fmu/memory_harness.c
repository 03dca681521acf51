/*
 * memory_harness.c - drives an FMU's binary through the FMI 2.0 calls under valgrind (tests/fmu/test_memory.py).
 *
 * usage: memory_harness <binary.so> <guid> <step [s]> <steps> <start time [s]> <Real vr> <Real vr>
 *
 * Twice over (instantiate ... free): setup, initialise, the steps with the FMU state got, reused, serialised and
 * deserialised half way, the two Reals asked for printed, the state set back and freed, a refused step (the
 * wrong time), terminate and reset, and the same again on the reset instance.  valgrind reports what leaks.
 */
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>

#include "fmi2Functions.h"

static void logger(fmi2ComponentEnvironment environment, fmi2String name, fmi2Status status, fmi2String category,
                   fmi2String message, ...) {
    (void)environment; (void)category;
    printf("[%s %d] %s\n", name, status, message);
}

#define BIND(name) name##TYPE *name = (name##TYPE *)dlsym(library, #name)

int main(int argc, char **argv) {
    void *library;
    if (argc != 8) {
        fputs("usage: memory_harness <binary.so> <guid> <step> <steps> <start> <Real vr> <Real vr>\n", stderr);
        return 2;
    }
    if ((library = dlopen(argv[1], RTLD_NOW)) == NULL) { fputs(dlerror(), stderr); return 2; }
    BIND(fmi2Instantiate); BIND(fmi2SetupExperiment); BIND(fmi2EnterInitializationMode);
    BIND(fmi2ExitInitializationMode); BIND(fmi2DoStep); BIND(fmi2GetReal); BIND(fmi2GetFMUstate);
    BIND(fmi2SetFMUstate); BIND(fmi2FreeFMUstate); BIND(fmi2SerializedFMUstateSize); BIND(fmi2SerializeFMUstate);
    BIND(fmi2DeSerializeFMUstate); BIND(fmi2Reset); BIND(fmi2Terminate); BIND(fmi2FreeInstance);
    fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};
    double step = atof(argv[3]);
    int steps = atoi(argv[4]);
    for (int round = 0; round < 2; round++) {
        fmi2Component c = fmi2Instantiate("harness", fmi2CoSimulation, argv[2], "", &callbacks, fmi2False, fmi2False);
        if (c == NULL) { fputs("fmi2Instantiate failed\n", stderr); return 1; }
        for (int pass = 0; pass < 2; pass++) {
            double t = atof(argv[5]), y[2];
            fmi2ValueReference vr[2] = {(fmi2ValueReference)atoi(argv[6]), (fmi2ValueReference)atoi(argv[7])};
            fmi2FMUstate state = NULL, copy = NULL;
            fmi2SetupExperiment(c, fmi2False, 0.0, t, fmi2False, 0.0);
            fmi2EnterInitializationMode(c);
            if (fmi2ExitInitializationMode(c) != fmi2OK) { fputs("initialisation failed\n", stderr); return 1; }
            for (int k = 0; k < steps; k++, t += step) {
                if (fmi2DoStep(c, t, step, fmi2True) != fmi2OK) { fputs("a step failed\n", stderr); return 1; }
                if (k == steps / 2) {
                    size_t size;
                    fmi2GetFMUstate(c, &state);
                    fmi2SerializedFMUstateSize(c, state, &size);
                    fmi2Byte *bytes = malloc(size);
                    fmi2SerializeFMUstate(c, state, bytes, size);
                    fmi2DeSerializeFMUstate(c, bytes, size, &copy);
                    free(bytes);
                    fmi2GetFMUstate(c, &state);  /* into the state already allocated */
                }
            }
            fmi2GetReal(c, vr, 2, y);
            printf("round %d pass %d: %.17g %.17g\n", round, pass, y[0], y[1]);
            fmi2SetFMUstate(c, copy);
            fmi2FreeFMUstate(c, &state);
            fmi2FreeFMUstate(c, &copy);
            fmi2DoStep(c, t + 1.0, step, fmi2False);  /* not the FMU's time: refused, logged */
            fmi2Terminate(c);
            fmi2Reset(c);
        }
        fmi2FreeInstance(c);
    }
    dlclose(library);
    return 0;
}
