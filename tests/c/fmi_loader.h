/* Load an FMI 2.0 shared library with dlopen and resolve its functions.
 * Used by the C test harness (tests/c/harness.c) and the C benchmark loop
 * (ci/bench/bench_loop.c).  Header-only; link with -ldl. */
#ifndef FMI_LOADER_H
#define FMI_LOADER_H

#include <dlfcn.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2FunctionTypes.h"

#define FMI2_FUNCTION_LIST(X)                                                                \
    X(GetTypesPlatform) X(GetVersion) X(SetDebugLogging) X(Instantiate) X(FreeInstance)      \
    X(SetupExperiment) X(EnterInitializationMode) X(ExitInitializationMode) X(Terminate)     \
    X(Reset) X(GetReal) X(GetInteger) X(GetBoolean) X(GetString) X(SetReal) X(SetInteger)    \
    X(SetBoolean) X(SetString) X(GetFMUstate) X(SetFMUstate) X(FreeFMUstate)                 \
    X(SerializedFMUstateSize) X(SerializeFMUstate) X(DeSerializeFMUstate)                    \
    X(GetDirectionalDerivative) X(EnterEventMode) X(NewDiscreteStates)                       \
    X(EnterContinuousTimeMode) X(CompletedIntegratorStep) X(SetTime) X(SetContinuousStates)  \
    X(GetDerivatives) X(GetEventIndicators) X(GetContinuousStates)                           \
    X(GetNominalsOfContinuousStates) X(SetRealInputDerivatives) X(GetRealOutputDerivatives)  \
    X(DoStep) X(CancelStep) X(GetStatus) X(GetRealStatus) X(GetIntegerStatus)                \
    X(GetBooleanStatus) X(GetStringStatus)

typedef struct {
    void *handle;
#define FMI_LOADER_FIELD(name) fmi2##name##TYPE *name;
    FMI2_FUNCTION_LIST(FMI_LOADER_FIELD)
#undef FMI_LOADER_FIELD
} Fmi2Api;

/* 0 on success; on failure prints why and returns -1 */
static int fmi2_load(Fmi2Api *api, const char *path) {
    memset(api, 0, sizeof *api);
    api->handle = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!api->handle) {
        fprintf(stderr, "dlopen(%s): %s\n", path, dlerror());
        return -1;
    }
#define FMI_LOADER_RESOLVE(name)                                                             \
    *(void **)(&api->name) = dlsym(api->handle, "fmi2" #name);                               \
    if (!api->name) {                                                                        \
        fprintf(stderr, "missing symbol fmi2" #name "\n");                                   \
        dlclose(api->handle);                                                                \
        api->handle = NULL;                                                                  \
        return -1;                                                                           \
    }
    FMI2_FUNCTION_LIST(FMI_LOADER_RESOLVE)
#undef FMI_LOADER_RESOLVE
    return 0;
}

static void fmi2_unload(Fmi2Api *api) {
    if (api->handle) dlclose(api->handle);
    api->handle = NULL;
}

/* Value references passed on the command line as name=vr. */
typedef struct {
    int n;
    const char *name[64];
    fmi2ValueReference vr[64];
} VrTable;

static int vr_table_parse(VrTable *t, int argc, char **argv) {
    t->n = 0;
    for (int i = 0; i < argc && t->n < 64; i++) {
        const char *eq = strchr(argv[i], '=');
        if (!eq) continue;
        t->name[t->n] = argv[i];
        t->vr[t->n] = (fmi2ValueReference)strtoul(eq + 1, NULL, 10);
        t->n++;
    }
    return t->n;
}

/* vr of variable name, or exits (the caller passed the wrong table) */
static fmi2ValueReference vr_of(const VrTable *t, const char *name) {
    size_t len = strlen(name);
    for (int i = 0; i < t->n; i++)
        if (strncmp(t->name[i], name, len) == 0 && t->name[i][len] == '=') return t->vr[i];
    fprintf(stderr, "no value reference for %s on the command line\n", name);
    exit(2);
}

static int vr_has(const VrTable *t, const char *name) {
    size_t len = strlen(name);
    for (int i = 0; i < t->n; i++)
        if (strncmp(t->name[i], name, len) == 0 && t->name[i][len] == '=') return 1;
    return 0;
}

#endif
