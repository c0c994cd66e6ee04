/* A closed-loop FMI 3.0 co-simulation host in C, for tests: the FMI 3.0 twin of
 * loop_host.c (same arguments, same output), through fmi3InstantiateCoSimulation,
 * fmi3EnterInitializationMode with the start time, fmi3GetFloat64/fmi3SetFloat64 with
 * nValues and fmi3DoStep with its out-arguments. No Python anywhere in the process.
 * Builds for x86_64-linux (dlopen) and x86_64-windows (LoadLibrary; runs under Wine).
 *
 * usage: loop_host3 PLANT_DIR PLANT_ID PLANT_TOKEN CTRL_DIR CTRL_ID CTRL_TOKEN STEPS
 *                   VR_THETA1 VR_OMEGA1 VR_TAU_A VR_E  CVR_THETA1 CVR_OMEGA1 CVR_TAU_A CVR_E
 * Prints "python: absent" or "python: loaded", then one line per communication point:
 * k theta1 omega1 tau_a E (%.17g).
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi3Functions.h"

#ifdef _WIN32
#define BINARIES "x86_64-windows"
#else
#define BINARIES "x86_64-linux"
#endif
#include "host_platform.h"

static void log_message(fmi3InstanceEnvironment env, fmi3Status status, fmi3String category,
                        fmi3String message) {
    fprintf(stderr, "[%d] %s %s: %s\n", (int)status, env ? (const char *)env : "",
            category ? category : "", message ? message : "");
}

typedef struct {
    fmi3InstantiateCoSimulationTYPE *instantiate;
    fmi3EnterInitializationModeTYPE *enter;
    fmi3ExitInitializationModeTYPE *exit_init;
    fmi3DoStepTYPE *step;
    fmi3GetFloat64TYPE *get;
    fmi3SetFloat64TYPE *set;
    fmi3TerminateTYPE *terminate;
    fmi3FreeInstanceTYPE *free_instance;
    fmi3Instance c;
} Fmu;

#define CHECK(call) CHECK_STATUS(call, fmi3Warning)

static int load(Fmu *f, const char *dir, const char *id, const char *token, const char *name) {
    char path[4096];
    Library lib = open_binary(dir, id, path, sizeof path);
    if (!lib) return 3;
    f->instantiate = (fmi3InstantiateCoSimulationTYPE *)symbol(lib, "fmi3InstantiateCoSimulation");
    f->enter = (fmi3EnterInitializationModeTYPE *)symbol(lib, "fmi3EnterInitializationMode");
    f->exit_init = (fmi3ExitInitializationModeTYPE *)symbol(lib, "fmi3ExitInitializationMode");
    f->step = (fmi3DoStepTYPE *)symbol(lib, "fmi3DoStep");
    f->get = (fmi3GetFloat64TYPE *)symbol(lib, "fmi3GetFloat64");
    f->set = (fmi3SetFloat64TYPE *)symbol(lib, "fmi3SetFloat64");
    f->terminate = (fmi3TerminateTYPE *)symbol(lib, "fmi3Terminate");
    f->free_instance = (fmi3FreeInstanceTYPE *)symbol(lib, "fmi3FreeInstance");
    if (!f->instantiate || !f->enter || !f->exit_init || !f->step || !f->get || !f->set ||
        !f->terminate || !f->free_instance) {
        fprintf(stderr, "missing FMI functions in %s\n", path);
        return 3;
    }
    f->c = f->instantiate(name, token, "", fmi3False, fmi3True, fmi3False, fmi3False, NULL, 0,
                          (fmi3InstanceEnvironment)name, log_message, NULL);
    if (!f->c) {
        fprintf(stderr, "instantiate %s failed\n", id);
        return 4;
    }
    return 0;
}

static int step(Fmu *f, double t, double h) {
    fmi3Boolean event = fmi3True, terminate = fmi3True, early = fmi3True;
    fmi3Float64 last = -1.0;
    CHECK(f->step(f->c, t, h, fmi3True, &event, &terminate, &early, &last));
    if (event || terminate || early || last != t + h) {
        fprintf(stderr, "fmi3DoStep out-arguments: %d %d %d %.17g\n", event, terminate, early, last);
        return 4;
    }
    return 0;
}

int main(int argc, char **argv) {
    if (argc < 16) {
        fprintf(stderr, "usage: see the head of loop_host3.c\n");
        return 2;
    }
    Fmu p, c;
    int rc = load(&p, argv[1], argv[2], argv[3], "plant");
    if (rc) return rc;
    rc = load(&c, argv[4], argv[5], argv[6], "controller");
    if (rc) return rc;
    int steps = atoi(argv[7]);
    fmi3ValueReference pout[3], pin, cin[3], cout;
    for (int k = 0; k < 3; k++) {
        pout[k] = (fmi3ValueReference)atoi(argv[8 + k]);
        cin[k] = (fmi3ValueReference)atoi(argv[12 + k]);
    }
    pin = (fmi3ValueReference)atoi(argv[11]);
    cout = (fmi3ValueReference)atoi(argv[15]);
    int py = python_loaded();
    printf("python: %s\n", py == 0 ? "absent" : py == 1 ? "loaded" : "unknown");
    const double h = 0.01;
    fmi3Float64 x[3], E;
    CHECK(p.enter(p.c, fmi3False, 0.0, 0.0, fmi3True, steps * h));
    CHECK(c.enter(c.c, fmi3False, 0.0, 0.0, fmi3True, steps * h));
    CHECK(p.exit_init(p.c));
    CHECK(c.exit_init(c.c));
    for (int k = 0; k <= steps; k++) {
        double t = k * h; /* t0 + k*h, never accumulated */
        CHECK(p.get(p.c, pout, 3, x, 3));
        CHECK(c.set(c.c, cin, 3, x, 3));
        CHECK(c.get(c.c, &cout, 1, &E, 1));
        CHECK(p.set(p.c, &pin, 1, &E, 1));
        printf("%d %.17g %.17g %.17g %.17g\n", k, x[0], x[1], x[2], E);
        if (k == steps) break;
        if ((rc = step(&p, t, h)) != 0) return rc;
        if ((rc = step(&c, t, h)) != 0) return rc;
    }
    CHECK(p.terminate(p.c));
    CHECK(c.terminate(c.c));
    p.free_instance(p.c);
    c.free_instance(c.c);
    return 0;
}
