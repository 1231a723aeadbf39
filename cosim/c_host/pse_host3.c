/*
 * A minimal non-Python FMI 3.0 co-simulation host for PSE.fmu built with
 * `pse fmu build --fmi-version 3` (or any FMI 3.0 co-simulation FMU): loads the binary of
 * an extracted FMU with dlopen, instantiates it, steps it with a constant communication
 * step and prints the requested Float64 variables (value references) as CSV, the first
 * column being the lastSuccessfulTime that fmi3DoStep reports.
 *
 *   gcc -O2 -I<fmi3 headers> pse_host3.c -ldl -o pse_host3
 *   ./pse_host3 [-r] <extracted FMU dir> <model identifier> <t_end> <step> [vr ...]
 *
 * -r: save the FMU state at the start (fmi3GetFMUState), run, go back to it
 * (fmi3SetFMUState) and run again: the rows are printed twice.
 *
 * PSE.fmu's binary holds no Python: it runs the model in a worker process (docs/fmu.md),
 * so this host needs no libpython, no LD_PRELOAD and no PYTHONPATH, and it ends by
 * returning from main().  Exit status: 0 ok, 2 usage/load error, 3 instantiation or
 * initialization failed, 4 a doStep failed, 5 an FMU state call failed.
 */
#include <dlfcn.h>
#include <limits.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi3Functions.h"

static void logger(fmi3InstanceEnvironment env, fmi3Status status, fmi3String category, fmi3String message)
{
    (void)env;
    fprintf(stderr, "status=%d %s: %s\n", (int)status, category ? category : "", message ? message : "");
}

#define LOAD(name)                                                          \
    name##TYPE* name = (name##TYPE*)dlsym(lib, #name);                     \
    if (!name) { fprintf(stderr, "missing %s\n", #name); return 2; }

int main(int argc, char** argv)
{
    int redo = argc > 1 && strcmp(argv[1], "-r") == 0;
    argv += redo;
    argc -= redo;
    if (argc < 5) {
        fprintf(stderr, "usage: %s [-r] FMU_DIR MODEL_IDENTIFIER T_END STEP [VR ...]\n", argv[0]);
        return 2;
    }
    const char* dir = argv[1];
    const char* model = argv[2];
    double t_end = atof(argv[3]), h = atof(argv[4]);
    char path[PATH_MAX], resources[PATH_MAX + 16];
    snprintf(path, sizeof path, "%s/binaries/x86_64-linux/%s.so", dir, model);
    snprintf(resources, sizeof resources, "%s/resources/", dir); /* FMI 3.0: a path, not a URI */

    void* lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!lib) { fprintf(stderr, "dlopen: %s\n", dlerror()); return 2; }
    LOAD(fmi3InstantiateCoSimulation) LOAD(fmi3EnterInitializationMode) LOAD(fmi3ExitInitializationMode)
    LOAD(fmi3DoStep) LOAD(fmi3GetFloat64) LOAD(fmi3Terminate) LOAD(fmi3FreeInstance) LOAD(fmi3GetFMUState)
    LOAD(fmi3SetFMUState) LOAD(fmi3FreeFMUState)

    fmi3Instance c = fmi3InstantiateCoSimulation("pse", "", resources, fmi3False, fmi3True, fmi3False, fmi3False,
                                                 NULL, 0, NULL, logger, NULL);
    if (!c) { fprintf(stderr, "fmi3InstantiateCoSimulation failed\n"); return 3; }
    if (fmi3EnterInitializationMode(c, fmi3False, 0.0, 0.0, fmi3True, t_end) > fmi3Warning ||
        fmi3ExitInitializationMode(c) > fmi3Warning) {
        fprintf(stderr, "initialization failed\n");
        return 3;
    }
    int nvr = argc - 5;
    if (nvr > 64) nvr = 64;
    fmi3ValueReference vr[64];
    fmi3Float64 val[64];
    for (int i = 0; i < nvr; i++) vr[i] = (fmi3ValueReference)atoi(argv[5 + i]);
    fmi3FMUState start = NULL;
    if (redo && fmi3GetFMUState(c, &start) > fmi3Warning) { fprintf(stderr, "fmi3GetFMUState failed\n"); return 5; }
    int rc = 0;
    long n = (long)(t_end / h + 0.5);
    for (int run = 0; run < 1 + redo && rc == 0; run++) {
        if (run > 0 && fmi3SetFMUState(c, start) > fmi3Warning) {
            fprintf(stderr, "fmi3SetFMUState failed\n");
            rc = 5;
            break;
        }
        double t = 0.0;
        for (long k = 0; k <= n; k++) {
            if (nvr > 0 && fmi3GetFloat64(c, vr, (size_t)nvr, val, (size_t)nvr) <= fmi3Warning) {
                printf("%.17g", t);
                for (int i = 0; i < nvr; i++) printf(",%.17g", val[i]);
                printf("\n");
            }
            if (k == n) break;
            fmi3Boolean event = fmi3False, terminate = fmi3False, early = fmi3False;
            fmi3Float64 last = -1.0;
            fmi3Status s = fmi3DoStep(c, k * h, h, fmi3True, &event, &terminate, &early, &last);
            if (s > fmi3Warning) {
                fprintf(stderr, "fmi3DoStep(%g) returned %d, lastSuccessfulTime %.17g\n", k * h, (int)s, last);
                rc = 4;
                break;
            }
            t = last;
        }
    }
    if (start) fmi3FreeFMUState(c, &start);
    fmi3Terminate(c);
    fmi3FreeInstance(c);
    dlclose(lib);
    return rc;
}
