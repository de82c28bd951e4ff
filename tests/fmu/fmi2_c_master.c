/*
 * A tiny FMI 2.0 co-simulation master in C (test helper of tests/fmu/test_fmu_c_host.py): dlopen the unpacked
 * FMU's linux64 binary, instantiate with logging off, optionally set model.file, initialize, take N steps, read
 * one Real output, terminate, free and return from main (so exit() runs every destructor).
 *
 * usage: fmi2_c_master UNPACKED_DIR STEPS STEP_SIZE VR_OUT [VR_MODEL_FILE MODEL_FILE]
 * prints to stderr (one line each): "log <status> <message>", "init <status>", "step <k> <status>",
 * "value <t> <v>", "leaving main".
 */
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>

#include "fmi2Functions.h"

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status, fmi2String category,
                   fmi2String message, ...)
{
    va_list args;
    (void)env;
    (void)name;
    (void)category;
    fprintf(stderr, "log %d ", (int)status);
    va_start(args, message);
    vfprintf(stderr, message, args);
    va_end(args);
    fputc('\n', stderr);
}

static void *get(void *lib, const char *name)
{
    void *f = dlsym(lib, name);
    if (f == NULL) {
        fprintf(stderr, "missing %s\n", name);
        exit(2);
    }
    return f;
}

int main(int argc, char **argv)
{
    char path[4096], resources[4096];
    void *lib;
    int steps, k, status;
    double h, t = 0.0, value = 0.0;
    fmi2ValueReference out;
    fmi2Component c;
    fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};
    fmi2InstantiateTYPE *instantiate;
    fmi2SetupExperimentTYPE *setup;
    fmi2EnterInitializationModeTYPE *enter;
    fmi2ExitInitializationModeTYPE *exit_init;
    fmi2SetStringTYPE *set_string;
    fmi2DoStepTYPE *do_step;
    fmi2GetRealTYPE *get_real;
    fmi2TerminateTYPE *terminate;
    fmi2FreeInstanceTYPE *free_instance;

    if (argc != 5 && argc != 7) {
        fprintf(stderr, "usage: %s DIR STEPS STEP_SIZE VR_OUT [VR_MODEL_FILE MODEL_FILE]\n", argv[0]);
        return 2;
    }
    steps = atoi(argv[2]);
    h = atof(argv[3]);
    out = (fmi2ValueReference)atoi(argv[4]);
    snprintf(path, sizeof path, "%s/binaries/linux64/GasBearingRotor.so", argv[1]);
    snprintf(resources, sizeof resources, "file://%s/resources", argv[1]);
    lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (lib == NULL) {
        fprintf(stderr, "dlopen failed: %s\n", dlerror());
        return 2;
    }
    /* POSIX: a dlsym result converts to a function pointer */
    *(void **)&instantiate = get(lib, "fmi2Instantiate");
    *(void **)&setup = get(lib, "fmi2SetupExperiment");
    *(void **)&enter = get(lib, "fmi2EnterInitializationMode");
    *(void **)&exit_init = get(lib, "fmi2ExitInitializationMode");
    *(void **)&set_string = get(lib, "fmi2SetString");
    *(void **)&do_step = get(lib, "fmi2DoStep");
    *(void **)&get_real = get(lib, "fmi2GetReal");
    *(void **)&terminate = get(lib, "fmi2Terminate");
    *(void **)&free_instance = get(lib, "fmi2FreeInstance");

    c = instantiate("c-master", fmi2CoSimulation, "", resources, &callbacks, fmi2False, fmi2False);
    if (c == NULL) {
        fprintf(stderr, "instantiate failed\n");
        return 3;
    }
    setup(c, fmi2False, 0.0, 0.0, fmi2False, 0.0);
    enter(c);
    if (argc == 7) {
        fmi2ValueReference vr = (fmi2ValueReference)atoi(argv[5]);
        fmi2String file = argv[6];
        set_string(c, &vr, 1, &file);
    }
    status = exit_init(c);
    fprintf(stderr, "init %d\n", status);
    for (k = 0; k < steps && status == fmi2OK; k++) {
        status = do_step(c, t, h, fmi2True);
        if (status != fmi2OK) fprintf(stderr, "step %d %d\n", k, status);
        else t += h;
    }
    get_real(c, &out, 1, &value);
    fprintf(stderr, "value %.17g %.17g\n", t, value);
    terminate(c);
    free_instance(c);
    fprintf(stderr, "leaving main\n");
    return 0;
}
