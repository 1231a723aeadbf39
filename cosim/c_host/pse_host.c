/*
 * A minimal non-Python FMI 2.0 co-simulation host for PSE.fmu (or any FMU): loads the
 * binary of an extracted FMU with dlopen, instantiates it, steps it with a constant
 * communication step and prints the requested variables (value references) as CSV.
 *
 *   gcc -O2 -I<fmi2 headers> pse_host.c -ldl -o pse_host
 *   ./pse_host <extracted FMU dir> <model identifier> <t_end> <step> [vr ...]
 *
 * PSE.fmu's binary holds no Python: it runs the model in a worker process (docs/fmu.md),
 * so this host needs no libpython, no LD_PRELOAD and no PYTHONPATH, and it ends by
 * returning from main().  Exit status: 0 ok, 2 usage/load error, 3 instantiation or
 * initialization failed, 4 a doStep failed.
 */
#include <dlfcn.h>
#include <limits.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status, fmi2String category,
                   fmi2String message, ...)
{
    (void)env;
    va_list args;
    va_start(args, message);
    fprintf(stderr, "[%s] status=%d %s: ", name, (int)status, category ? category : "");
    vfprintf(stderr, message, args);
    fputc('\n', stderr);
    va_end(args);
}

#define LOAD(name)                                                          \
    name##TYPE* name = (name##TYPE*)dlsym(lib, #name);                     \
    if (!name) { fprintf(stderr, "missing %s\n", #name); return 2; }

int main(int argc, char** argv)
{
    if (argc < 5) {
        fprintf(stderr, "usage: %s FMU_DIR MODEL_IDENTIFIER T_END STEP [VR ...]\n", argv[0]);
        return 2;
    }
    const char* dir = argv[1];
    const char* model = argv[2];
    double t_end = atof(argv[3]), h = atof(argv[4]);
    char path[PATH_MAX], resources[PATH_MAX + 16];
    snprintf(path, sizeof path, "%s/binaries/linux64/%s.so", dir, model);
    snprintf(resources, sizeof resources, "file://%s/resources", dir);

    void* lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!lib) { fprintf(stderr, "dlopen: %s\n", dlerror()); return 2; }
    LOAD(fmi2Instantiate) LOAD(fmi2SetupExperiment) LOAD(fmi2EnterInitializationMode)
    LOAD(fmi2ExitInitializationMode) LOAD(fmi2DoStep) LOAD(fmi2GetReal) LOAD(fmi2Terminate)
    LOAD(fmi2FreeInstance)

    fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    fmi2Component c = fmi2Instantiate("pse", fmi2CoSimulation, "", resources, &cb, fmi2False, fmi2True);
    if (!c) { fprintf(stderr, "fmi2Instantiate failed\n"); return 3; }
    if (fmi2SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2True, t_end) > fmi2Warning ||
        fmi2EnterInitializationMode(c) > fmi2Warning || fmi2ExitInitializationMode(c) > fmi2Warning) {
        fprintf(stderr, "initialization failed\n");
        return 3;
    }
    int nvr = argc - 5;
    fmi2ValueReference vr[64];
    fmi2Real val[64];
    for (int i = 0; i < nvr && i < 64; i++) vr[i] = (fmi2ValueReference)atoi(argv[5 + i]);
    int rc = 0;
    long n = (long)(t_end / h + 0.5);
    for (long k = 0; k <= n; k++) {
        double t = k * h;
        if (nvr > 0 && fmi2GetReal(c, vr, (size_t)nvr, val) <= fmi2Warning) {
            printf("%.17g", t);
            for (int i = 0; i < nvr; i++) printf(",%.17g", val[i]);
            printf("\n");
        }
        if (k == n) break;
        fmi2Status s = fmi2DoStep(c, t, h, fmi2True);
        if (s > fmi2Warning) { fprintf(stderr, "fmi2DoStep(%g) returned %d\n", t, (int)s); rc = 4; break; }
    }
    fmi2Terminate(c);
    fmi2FreeInstance(c);
    dlclose(lib);
    return rc;
}
