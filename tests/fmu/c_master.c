/*
 * A minimal FMI 2.0 co-simulation master in C (test of the native FMU without Python):
 *
 *   c_master BINARY RESOURCE_URI GUID STEP N VR_OUT...
 *
 * dlopens the binary, instantiates it with a logger, initializes with the start values, runs N steps of STEP s,
 * takes the FMU state, serializes and de-serializes it, runs N more steps recording the outputs VR_OUT, restores the
 * de-serialized state, runs the N steps again and checks that the outputs are bit-identical; frees everything,
 * dlcloses and exits 0 (1 on any failure, with the reason on stderr).
 */
#define _POSIX_C_SOURCE 200809L
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

static int n_errors = 0;

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status, fmi2String category,
                   fmi2String message, ...) {
    (void)env;
    if (status >= fmi2Discard) n_errors++;
    fprintf(stderr, "[%s] %d %s: %s\n", name ? name : "?", (int)status, category ? category : "", message);
}

#define LOAD(name)                                                                 \
    name##TYPE *name = (name##TYPE *)dlsym(lib, #name);                            \
    if (!name) {                                                                   \
        fprintf(stderr, "symbol %s missing: %s\n", #name, dlerror());              \
        return 1;                                                                  \
    }

#define CHECK(call)                                                                \
    do {                                                                           \
        fmi2Status s_ = (call);                                                    \
        if (s_ != fmi2OK) {                                                        \
            fprintf(stderr, "%s returned %d (line %d)\n", #call, (int)s_, __LINE__); \
            return 1;                                                              \
        }                                                                          \
    } while (0)

static int run(void *lib, const char *uri, const char *guid, double h, int n, const fmi2ValueReference *vr,
               size_t nvr) {
    fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    fmi2Component c;
    fmi2FMUstate state = NULL, copy = NULL;
    size_t size = 0;
    fmi2Byte *bytes;
    double *first, *second, t = 0.0, t_saved;
    int k;
    LOAD(fmi2Instantiate)
    LOAD(fmi2FreeInstance)
    LOAD(fmi2SetupExperiment)
    LOAD(fmi2EnterInitializationMode)
    LOAD(fmi2ExitInitializationMode)
    LOAD(fmi2Terminate)
    LOAD(fmi2DoStep)
    LOAD(fmi2GetReal)
    LOAD(fmi2GetFMUstate)
    LOAD(fmi2SetFMUstate)
    LOAD(fmi2FreeFMUstate)
    LOAD(fmi2SerializedFMUstateSize)
    LOAD(fmi2SerializeFMUstate)
    LOAD(fmi2DeSerializeFMUstate)

    c = fmi2Instantiate("c_master", fmi2CoSimulation, guid, uri, &cb, fmi2False, fmi2False);
    if (!c) {
        fprintf(stderr, "fmi2Instantiate failed\n");
        return 1;
    }
    CHECK(fmi2SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0));
    CHECK(fmi2EnterInitializationMode(c));
    CHECK(fmi2ExitInitializationMode(c));
    for (k = 0; k < n; k++, t += h) CHECK(fmi2DoStep(c, t, h, fmi2True));
    CHECK(fmi2GetFMUstate(c, &state));
    CHECK(fmi2SerializedFMUstateSize(c, state, &size));
    bytes = malloc(size);
    first = malloc(sizeof(double) * nvr * (size_t)n);
    second = malloc(sizeof(double) * nvr * (size_t)n);
    if (!bytes || !first || !second) return 1;
    CHECK(fmi2SerializeFMUstate(c, state, bytes, size));
    CHECK(fmi2DeSerializeFMUstate(c, bytes, size, &copy));
    t_saved = t;
    for (k = 0; k < n; k++, t += h) {
        CHECK(fmi2DoStep(c, t, h, fmi2True));
        CHECK(fmi2GetReal(c, vr, nvr, first + (size_t)k * nvr));
    }
    CHECK(fmi2SetFMUstate(c, copy));
    t = t_saved;
    for (k = 0; k < n; k++, t += h) {
        CHECK(fmi2DoStep(c, t, h, fmi2True));
        CHECK(fmi2GetReal(c, vr, nvr, second + (size_t)k * nvr));
    }
    if (memcmp(first, second, sizeof(double) * nvr * (size_t)n) != 0) {
        fprintf(stderr, "the rerun from the restored state differs\n");
        return 1;
    }
    printf("%d steps, state %zu bytes, rerun bit-identical, last output %.17g\n", 3 * n, size,
           first[nvr * (size_t)n - 1]);
    CHECK(fmi2FreeFMUstate(c, &state));
    CHECK(fmi2FreeFMUstate(c, &copy));
    CHECK(fmi2Terminate(c));
    fmi2FreeInstance(c);
    free(bytes);
    free(first);
    free(second);
    return n_errors ? 1 : 0;
}

int main(int argc, char **argv) {
    fmi2ValueReference vr[64];
    size_t nvr = 0;
    int i, code;
    void *lib;
    if (argc < 7) {
        fprintf(stderr, "usage: %s BINARY RESOURCE_URI GUID STEP N VR_OUT...\n", argv[0]);
        return 2;
    }
    for (i = 6; i < argc && nvr < 64; i++) vr[nvr++] = (fmi2ValueReference)strtoul(argv[i], NULL, 10);
    lib = dlopen(argv[1], RTLD_NOW | RTLD_LOCAL);
    if (!lib) {
        fprintf(stderr, "dlopen failed: %s\n", dlerror());
        return 1;
    }
    code = run(lib, argv[2], argv[3], strtod(argv[4], NULL), atoi(argv[5]), vr, nvr);
    if (dlclose(lib) != 0) {
        fprintf(stderr, "dlclose failed: %s\n", dlerror());
        return 1;
    }
    return code;
}
