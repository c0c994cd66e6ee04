/* A closed-loop FMI 2.0 co-simulation host in C, for tests: a plant and a controller,
 * coupled as the master couples them (plant outputs -> controller inputs -> controller E
 * -> plant input, then both step), with no Python anywhere in the process. Builds for
 * linux64 (dlopen) and win64 (LoadLibrary; runs under Wine).
 *
 * usage: loop_host PLANT_DIR PLANT_ID PLANT_GUID CTRL_DIR CTRL_ID CTRL_GUID STEPS
 *                  VR_THETA1 VR_OMEGA1 VR_TAU_A VR_E  CVR_THETA1 CVR_OMEGA1 CVR_TAU_A CVR_E
 * Prints "python: absent" or "python: loaded" (from the process's own module list), then
 * one line per communication point: k theta1 omega1 tau_a E (%.17g).
 */
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

#ifdef _WIN32
#define BINARIES "win64"
#else
#define BINARIES "linux64"
#endif
#include "host_platform.h"

static void logger(fmi2ComponentEnvironment env, fmi2String instance, fmi2Status status,
                   fmi2String category, fmi2String message, ...) {
    va_list args;
    (void)env;
    va_start(args, message);
    fprintf(stderr, "[%d] %s %s: ", (int)status, instance ? instance : "", category ? category : "");
    vfprintf(stderr, message, args);
    fprintf(stderr, "\n");
    va_end(args);
}

typedef struct {
    fmi2InstantiateTYPE *instantiate;
    fmi2SetupExperimentTYPE *setup;
    fmi2EnterInitializationModeTYPE *enter;
    fmi2ExitInitializationModeTYPE *exit_init;
    fmi2DoStepTYPE *step;
    fmi2GetRealTYPE *get;
    fmi2SetRealTYPE *set;
    fmi2TerminateTYPE *terminate;
    fmi2FreeInstanceTYPE *free_instance;
    fmi2Component c;
} Fmu;

#define CHECK(call) CHECK_STATUS(call, fmi2Warning)

static int load(Fmu *f, const char *dir, const char *id, const char *guid, const char *name,
                const fmi2CallbackFunctions *cb) {
    char path[4096];
    Library lib = open_binary(dir, id, path, sizeof path);
    if (!lib) return 3;
    f->instantiate = (fmi2InstantiateTYPE *)symbol(lib, "fmi2Instantiate");
    f->setup = (fmi2SetupExperimentTYPE *)symbol(lib, "fmi2SetupExperiment");
    f->enter = (fmi2EnterInitializationModeTYPE *)symbol(lib, "fmi2EnterInitializationMode");
    f->exit_init = (fmi2ExitInitializationModeTYPE *)symbol(lib, "fmi2ExitInitializationMode");
    f->step = (fmi2DoStepTYPE *)symbol(lib, "fmi2DoStep");
    f->get = (fmi2GetRealTYPE *)symbol(lib, "fmi2GetReal");
    f->set = (fmi2SetRealTYPE *)symbol(lib, "fmi2SetReal");
    f->terminate = (fmi2TerminateTYPE *)symbol(lib, "fmi2Terminate");
    f->free_instance = (fmi2FreeInstanceTYPE *)symbol(lib, "fmi2FreeInstance");
    if (!f->instantiate || !f->setup || !f->enter || !f->exit_init || !f->step || !f->get || !f->set ||
        !f->terminate || !f->free_instance) {
        fprintf(stderr, "missing FMI functions in %s\n", path);
        return 3;
    }
    f->c = f->instantiate(name, fmi2CoSimulation, guid, "", cb, fmi2False, fmi2True);
    if (!f->c) {
        fprintf(stderr, "instantiate %s failed\n", id);
        return 4;
    }
    return 0;
}

int main(int argc, char **argv) {
    if (argc < 16) {
        fprintf(stderr, "usage: see the head of loop_host.c\n");
        return 2;
    }
    fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    Fmu p, c;
    int rc = load(&p, argv[1], argv[2], argv[3], "plant", &cb);
    if (rc) return rc;
    rc = load(&c, argv[4], argv[5], argv[6], "controller", &cb);
    if (rc) return rc;
    int steps = atoi(argv[7]);
    fmi2ValueReference pout[3], pin, cin[3], cout;
    for (int k = 0; k < 3; k++) {
        pout[k] = (fmi2ValueReference)atoi(argv[8 + k]);
        cin[k] = (fmi2ValueReference)atoi(argv[12 + k]);
    }
    pin = (fmi2ValueReference)atoi(argv[11]);
    cout = (fmi2ValueReference)atoi(argv[15]);
    int py = python_loaded();
    printf("python: %s\n", py == 0 ? "absent" : py == 1 ? "loaded" : "unknown");
    const double h = 0.01;
    fmi2Real x[3], E;
    CHECK(p.setup(p.c, fmi2False, 0.0, 0.0, fmi2False, 0.0));
    CHECK(c.setup(c.c, fmi2False, 0.0, 0.0, fmi2False, 0.0));
    CHECK(p.enter(p.c));
    CHECK(c.enter(c.c));
    CHECK(p.exit_init(p.c));
    CHECK(c.exit_init(c.c));
    for (int k = 0; k <= steps; k++) {
        double t = k * h; /* t0 + k*h, never accumulated */
        CHECK(p.get(p.c, pout, 3, x));
        CHECK(c.set(c.c, cin, 3, x));
        CHECK(c.get(c.c, &cout, 1, &E));
        CHECK(p.set(p.c, &pin, 1, &E));
        printf("%d %.17g %.17g %.17g %.17g\n", k, x[0], x[1], x[2], E);
        if (k == steps) break;
        CHECK(p.step(p.c, t, h, fmi2True));
        CHECK(c.step(c.c, t, h, fmi2True));
    }
    CHECK(p.terminate(p.c));
    CHECK(c.terminate(c.c));
    p.free_instance(p.c);
    c.free_instance(c.c);
    return 0;
}
