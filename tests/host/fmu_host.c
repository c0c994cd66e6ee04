/* A minimal FMI 2.0 co-simulation host in C, for tests: it loads an extracted FMU's
 * shared library, runs it and unloads it, several times in one process.
 *
 * usage: fmu_host UNZIPDIR MODEL_IDENTIFIER GUID CYCLES STEPS [VR VALUE]...
 * Each cycle: dlopen, instantiate, setup, initialize, set the given reals, STEPS steps
 * of 0.01 s, print the reals of value references 1..4, terminate, free, dlclose.
 * Exit status 0 only if every call returned fmi2OK (warnings are printed, not fatal).
 */
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

static void logger(fmi2ComponentEnvironment env, fmi2String instance, fmi2Status status,
                   fmi2String category, fmi2String message, ...) {
    va_list args;
    (void)env;
    va_start(args, message);
    fprintf(stderr, "[%d] %s %s: ", (int)status, instance ? instance : "",
            category ? category : "");
    vfprintf(stderr, message, args);
    fprintf(stderr, "\n");
    va_end(args);
}

#define LOAD(name)                                                            \
    name##TYPE *name = (name##TYPE *)dlsym(lib, #name);                       \
    if (!name) { fprintf(stderr, "missing %s\n", #name); return 3; }

#define CHECK(call)                                                           \
    do { fmi2Status s_ = (call);                                              \
         if (s_ > fmi2Warning) { fprintf(stderr, "%s -> %d\n", #call, s_); return 4; } \
    } while (0)

int main(int argc, char **argv) {
    if (argc < 6) {
        fprintf(stderr, "usage: %s UNZIPDIR MODEL_ID GUID CYCLES STEPS [VR VALUE]...\n", argv[0]);
        return 2;
    }
    const char *dir = argv[1], *model = argv[2], *guid = argv[3];
    int cycles = atoi(argv[4]), steps = atoi(argv[5]);
    char libpath[4096], resources[4096];
    snprintf(libpath, sizeof libpath, "%s/binaries/linux64/%s.so", dir, model);
    snprintf(resources, sizeof resources, "file://%s/resources", dir);
    for (int c = 0; c < cycles; c++) {
        void *lib = dlopen(libpath, RTLD_NOW | RTLD_LOCAL);
        if (!lib) { fprintf(stderr, "dlopen: %s\n", dlerror()); return 3; }
        LOAD(fmi2Instantiate) LOAD(fmi2SetupExperiment) LOAD(fmi2EnterInitializationMode)
        LOAD(fmi2ExitInitializationMode) LOAD(fmi2DoStep) LOAD(fmi2GetReal) LOAD(fmi2SetReal)
        LOAD(fmi2Terminate) LOAD(fmi2FreeInstance)
        fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
        fmi2Component comp = fmi2Instantiate("host", fmi2CoSimulation, guid, resources, &cb,
                                             fmi2False, fmi2True);
        if (!comp) { fprintf(stderr, "instantiate failed\n"); return 4; }
        CHECK(fmi2SetupExperiment(comp, fmi2False, 0.0, 0.0, fmi2False, 0.0));
        CHECK(fmi2EnterInitializationMode(comp));
        for (int a = 6; a + 1 < argc; a += 2) {
            fmi2ValueReference vr = (fmi2ValueReference)atoi(argv[a]);
            fmi2Real v = atof(argv[a + 1]);
            CHECK(fmi2SetReal(comp, &vr, 1, &v));
        }
        CHECK(fmi2ExitInitializationMode(comp));
        for (int k = 0; k < steps; k++) CHECK(fmi2DoStep(comp, k * 0.01, 0.01, fmi2True));
        fmi2ValueReference vrs[4] = {1, 2, 3, 4}; /* the first four variables */
        fmi2Real out[4];
        CHECK(fmi2GetReal(comp, vrs, 4, out));
        printf("cycle %d: %.17g %.17g %.17g %.17g\n", c, out[0], out[1], out[2], out[3]);
        fflush(stdout);
        CHECK(fmi2Terminate(comp));
        fmi2FreeInstance(comp);
        dlclose(lib);
    }
    return 0;
}
