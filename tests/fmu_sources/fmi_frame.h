/* The FMI 2.0 / 3.0 functions around a small test model, for the importer's tests.
 *
 * A model file defines NR, NI, NB, NS (its Float64, integer, Boolean and String variables),
 * NX and NZ (continuous states and event indicators), CS_STEP (s, the Co-Simulation
 * internal step), the index arrays XI and DXI (states and their derivatives in r[]), and
 * start(), calculate(), indicators() and event() (and step_completed() if it defines
 * STEP_HOOK: the flags of completedIntegratorStep); then it includes this file, built with
 * -DFMI_VERSION=2 or 3. Value references: r[k] is k, i[k] is 100 + k, b[k] is 200 + k and
 * s[k] is 300 + k. Functions not defined here are generated as stubs returning an error.
 */
#include <math.h>
#include <stdbool.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

typedef struct {
    double time, next_event, r[NR + 1];
    int64_t i[NI + 1];
    bool b[NB + 1], next_event_defined, terminate, states_changed, early_return_allowed;
    bool iterate_again; /* set by event(): ask the importer for one more event iteration */
    bool discard; /* set by event(): doStep returns Discard without terminating */
    char *s[NS + 1];
    double z[NZ + 1];
} Model;

static void start(Model *m);
static void calculate(Model *m);
static void indicators(Model *m, double *z);
static void event(Model *m);
#ifdef STEP_HOOK
static void step_completed(Model *m, bool *enter_event, bool *terminate);
#else
static void step_completed(Model *m, bool *enter_event, bool *terminate) {
    *enter_event = *terminate = false;
}
#endif

#define EPS 1e-12

static void set_string(Model *m, int k, const char *value) {
    free(m->s[k]);
    m->s[k] = malloc(strlen(value) + 1);
    strcpy(m->s[k], value);
}

static Model *new_model(void) {
    Model *m = calloc(1, sizeof(Model));
    start(m);
    return m;
}

static void free_model(Model *m) {
    for (int k = 0; k < NS; k++) free(m->s[k]);
    free(m);
}

/* An RK4 step of h (s), then the time and state events it ends on; whether one did. */
static bool internal_step(Model *m, double h) {
    double x0[NX + 1], k[4][NX + 1];
    const double c[4] = {0.0, 0.5, 0.5, 1.0}, w[4] = {1.0, 2.0, 2.0, 1.0};
    double t0 = m->time;
    for (int j = 0; j < NX; j++) x0[j] = m->r[XI[j]];
    for (int s = 0; s < 4; s++) {
        m->time = t0 + c[s] * h;
        for (int j = 0; j < NX; j++) m->r[XI[j]] = x0[j] + (s ? c[s] * h * k[s - 1][j] : 0.0);
        calculate(m);
        for (int j = 0; j < NX; j++) k[s][j] = m->r[DXI[j]];
    }
    for (int j = 0; j < NX; j++) {
        double sum = 0.0;
        for (int s = 0; s < 4; s++) sum += w[s] * k[s][j];
        m->r[XI[j]] = x0[j] + h / 6.0 * sum;
    }
    m->time = t0 + h;
    calculate(m);
    double z[NZ + 1];
    indicators(m, z);
    bool crossed = false;
    for (int j = 0; j < NZ; j++) crossed |= (m->z[j] > 0) != (z[j] > 0);
    bool due = crossed || (m->next_event_defined && m->time >= m->next_event - EPS);
    if (due) do {
        m->iterate_again = false;
        event(m);
    } while (m->iterate_again);
    indicators(m, m->z);
    return due;
}

/* Co-Simulation: advance to t + h, stopping early at a termination request, or at any
 * event when early return is allowed (FMI 3). */
static void do_step(Model *m, double t, double h) {
    double end = t + h;
    m->time = t;
    while (m->time < end - EPS && !m->terminate) {
        double step = fmin(CS_STEP, end - m->time);
        if (m->next_event_defined && m->next_event > m->time + EPS
            && m->next_event < m->time + step) step = m->next_event - m->time;
        if (internal_step(m, step) && m->early_return_allowed) break;
    }
}

static void after_initialization(Model *m) {
    calculate(m);
    event(m);
    indicators(m, m->z);
}

#if FMI_VERSION == 2
#include "fmi2FunctionTypes.h"
#define OK fmi2OK

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return "2.0"; }
fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n,
                               const fmi2String categories[]) { return OK; }
fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid,
                              fmi2String resources, const fmi2CallbackFunctions *f,
                              fmi2Boolean visible, fmi2Boolean logging) { return new_model(); }
void fmi2FreeInstance(fmi2Component c) { free_model(c); }
fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tol_defined, fmi2Real tol,
                               fmi2Real t0, fmi2Boolean stop_defined, fmi2Real stop) {
    ((Model *)c)->time = t0;
    return OK;
}
fmi2Status fmi2EnterInitializationMode(fmi2Component c) { return OK; }
fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    after_initialization(c);
    return OK;
}
fmi2Status fmi2Terminate(fmi2Component c) { return OK; }
fmi2Status fmi2Reset(fmi2Component c) { return fmi2Error; }

#define ACCESS(Name, T, arr, base, size)                                                  \
    fmi2Status fmi2Get##Name(fmi2Component c, const fmi2ValueReference vr[], size_t n,   \
                             T value[]) {                                                 \
        Model *m = c;                                                                     \
        calculate(m);                                                                     \
        for (size_t k = 0; k < n; k++) {                                                  \
            if (vr[k] < base || vr[k] >= base + size) return fmi2Error;                    \
            value[k] = (T)m->arr[vr[k] - base];                                           \
        }                                                                                 \
        return OK;                                                                        \
    }                                                                                     \
    fmi2Status fmi2Set##Name(fmi2Component c, const fmi2ValueReference vr[], size_t n,   \
                             const T value[]) {                                           \
        Model *m = c;                                                                     \
        for (size_t k = 0; k < n; k++) {                                                  \
            if (vr[k] < base || vr[k] >= base + size) return fmi2Error;                    \
            m->arr[vr[k] - base] = value[k];                                              \
        }                                                                                 \
        return OK;                                                                        \
    }
ACCESS(Real, fmi2Real, r, 0, NR)
ACCESS(Integer, fmi2Integer, i, 100, NI)
ACCESS(Boolean, fmi2Boolean, b, 200, NB)

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                         fmi2String value[]) {
    Model *m = c;
    calculate(m);
    for (size_t k = 0; k < n; k++) {
        if (vr[k] < 300 || vr[k] >= 300 + NS) return fmi2Error;
        value[k] = m->s[vr[k] - 300];
    }
    return OK;
}
fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                         const fmi2String value[]) {
    for (size_t k = 0; k < n; k++) {
        if (vr[k] < 300 || vr[k] >= 300 + NS) return fmi2Error;
        set_string(c, vr[k] - 300, value[k]);
    }
    return OK;
}

fmi2Status fmi2EnterEventMode(fmi2Component c) { return OK; }
fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *info) {
    Model *m = c;
    m->states_changed = false;
    calculate(m);
    event(m);
    info->newDiscreteStatesNeeded = m->iterate_again;
    m->iterate_again = false;
    info->terminateSimulation = m->terminate;
    info->nominalsOfContinuousStatesChanged = fmi2False;
    info->valuesOfContinuousStatesChanged = m->states_changed;
    info->nextEventTimeDefined = m->next_event_defined;
    info->nextEventTime = m->next_event;
    return OK;
}
fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c) { return OK; }
fmi2Status fmi2CompletedIntegratorStep(fmi2Component c, fmi2Boolean no_set,
                                       fmi2Boolean *enter_event, fmi2Boolean *terminate) {
    bool enter, stop;
    calculate(c);
    step_completed(c, &enter, &stop);
    *enter_event = enter;
    *terminate = stop;
    return OK;
}
fmi2Status fmi2SetTime(fmi2Component c, fmi2Real t) {
    ((Model *)c)->time = t;
    return OK;
}
fmi2Status fmi2SetContinuousStates(fmi2Component c, const fmi2Real x[], size_t n) {
    for (size_t j = 0; j < n; j++) ((Model *)c)->r[XI[j]] = x[j];
    return OK;
}
fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t n) {
    for (size_t j = 0; j < n; j++) x[j] = ((Model *)c)->r[XI[j]];
    return OK;
}
fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real dx[], size_t n) {
    calculate(c);
    for (size_t j = 0; j < n; j++) dx[j] = ((Model *)c)->r[DXI[j]];
    return OK;
}
fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real z[], size_t n) {
    calculate(c);
    indicators(c, z);
    return OK;
}
fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component c, fmi2Real x[], size_t n) {
    for (size_t j = 0; j < n; j++) x[j] = 1.0;
    return OK;
}
fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean no_set) {
    do_step(c, t, h);
    /* FMI 2 has no terminate flag on doStep: Discard, then fmi2Terminated. */
    return ((Model *)c)->terminate || ((Model *)c)->discard ? fmi2Discard : OK;
}
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *v) {
    if (s != fmi2Terminated) return fmi2Discard;
    *v = ((Model *)c)->terminate;
    return OK;
}
fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *v) {
    if (s != fmi2LastSuccessfulTime) return fmi2Discard;
    *v = ((Model *)c)->time;
    return OK;
}

#else
#include "fmi3FunctionTypes.h"
#define OK fmi3OK

const char *fmi3GetVersion(void) { return "3.0"; }
fmi3Status fmi3SetDebugLogging(fmi3Instance c, fmi3Boolean on, size_t n,
                               const fmi3String categories[]) { return OK; }
fmi3Instance fmi3InstantiateModelExchange(fmi3String name, fmi3String token,
                                          fmi3String resources, fmi3Boolean visible,
                                          fmi3Boolean logging, fmi3InstanceEnvironment env,
                                          fmi3LogMessageCallback log) { return new_model(); }
fmi3Instance fmi3InstantiateCoSimulation(fmi3String name, fmi3String token,
                                         fmi3String resources, fmi3Boolean visible,
                                         fmi3Boolean logging, fmi3Boolean event_mode,
                                         fmi3Boolean early_return,
                                         const fmi3ValueReference required[], size_t n,
                                         fmi3InstanceEnvironment env,
                                         fmi3LogMessageCallback log,
                                         fmi3IntermediateUpdateCallback update) {
    Model *m = new_model();
    m->early_return_allowed = early_return;
    return m;
}
void fmi3FreeInstance(fmi3Instance c) { free_model(c); }
fmi3Status fmi3EnterInitializationMode(fmi3Instance c, fmi3Boolean tol_defined, fmi3Float64 tol,
                                       fmi3Float64 t0, fmi3Boolean stop_defined,
                                       fmi3Float64 stop) {
    ((Model *)c)->time = t0;
    return OK;
}
fmi3Status fmi3ExitInitializationMode(fmi3Instance c) {
    after_initialization(c);
    return OK;
}
fmi3Status fmi3Terminate(fmi3Instance c) { return OK; }
fmi3Status fmi3Reset(fmi3Instance c) { return fmi3Error; }
fmi3Status fmi3EnterEventMode(fmi3Instance c) { return OK; }
fmi3Status fmi3EnterStepMode(fmi3Instance c) { return OK; }

#define ACCESS(Name, T, arr, base, size)                                                  \
    fmi3Status fmi3Get##Name(fmi3Instance c, const fmi3ValueReference vr[], size_t n,    \
                             T value[], size_t nv) {                                      \
        Model *m = c;                                                                     \
        calculate(m);                                                                     \
        for (size_t k = 0; k < n; k++) {                                                  \
            if (vr[k] < base || vr[k] >= base + size) return fmi3Error;                    \
            value[k] = (T)m->arr[vr[k] - base];                                           \
        }                                                                                 \
        return OK;                                                                        \
    }                                                                                     \
    fmi3Status fmi3Set##Name(fmi3Instance c, const fmi3ValueReference vr[], size_t n,    \
                             const T value[], size_t nv) {                                \
        Model *m = c;                                                                     \
        for (size_t k = 0; k < n; k++) {                                                  \
            if (vr[k] < base || vr[k] >= base + size) return fmi3Error;                    \
            m->arr[vr[k] - base] = value[k];                                              \
        }                                                                                 \
        return OK;                                                                        \
    }
ACCESS(Float64, fmi3Float64, r, 0, NR)
ACCESS(Float32, fmi3Float32, r, 0, NR)
ACCESS(Int8, fmi3Int8, i, 100, NI)
ACCESS(UInt8, fmi3UInt8, i, 100, NI)
ACCESS(Int16, fmi3Int16, i, 100, NI)
ACCESS(UInt16, fmi3UInt16, i, 100, NI)
ACCESS(Int32, fmi3Int32, i, 100, NI)
ACCESS(UInt32, fmi3UInt32, i, 100, NI)
ACCESS(Int64, fmi3Int64, i, 100, NI)
ACCESS(UInt64, fmi3UInt64, i, 100, NI)
ACCESS(Boolean, fmi3Boolean, b, 200, NB)

fmi3Status fmi3GetString(fmi3Instance c, const fmi3ValueReference vr[], size_t n,
                         fmi3String value[], size_t nv) {
    Model *m = c;
    calculate(m);
    for (size_t k = 0; k < n; k++) {
        if (vr[k] < 300 || vr[k] >= 300 + NS) return fmi3Error;
        value[k] = m->s[vr[k] - 300];
    }
    return OK;
}
fmi3Status fmi3SetString(fmi3Instance c, const fmi3ValueReference vr[], size_t n,
                         const fmi3String value[], size_t nv) {
    for (size_t k = 0; k < n; k++) {
        if (vr[k] < 300 || vr[k] >= 300 + NS) return fmi3Error;
        set_string(c, vr[k] - 300, value[k]);
    }
    return OK;
}

fmi3Status fmi3UpdateDiscreteStates(fmi3Instance c, fmi3Boolean *needed, fmi3Boolean *terminate,
                                    fmi3Boolean *nominals, fmi3Boolean *values,
                                    fmi3Boolean *defined, fmi3Float64 *next) {
    Model *m = c;
    m->states_changed = false;
    calculate(m);
    event(m);
    *needed = m->iterate_again;
    m->iterate_again = false;
    *terminate = m->terminate;
    *nominals = false;
    *values = m->states_changed;
    *defined = m->next_event_defined;
    *next = m->next_event;
    return OK;
}
fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance c) { return OK; }
fmi3Status fmi3CompletedIntegratorStep(fmi3Instance c, fmi3Boolean no_set,
                                       fmi3Boolean *enter_event, fmi3Boolean *terminate) {
    calculate(c);
    step_completed(c, enter_event, terminate);
    return OK;
}
fmi3Status fmi3SetTime(fmi3Instance c, fmi3Float64 t) {
    ((Model *)c)->time = t;
    return OK;
}
fmi3Status fmi3SetContinuousStates(fmi3Instance c, const fmi3Float64 x[], size_t n) {
    for (size_t j = 0; j < n; j++) ((Model *)c)->r[XI[j]] = x[j];
    return OK;
}
fmi3Status fmi3GetContinuousStates(fmi3Instance c, fmi3Float64 x[], size_t n) {
    for (size_t j = 0; j < n; j++) x[j] = ((Model *)c)->r[XI[j]];
    return OK;
}
fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance c, fmi3Float64 dx[], size_t n) {
    calculate(c);
    for (size_t j = 0; j < n; j++) dx[j] = ((Model *)c)->r[DXI[j]];
    return OK;
}
fmi3Status fmi3GetEventIndicators(fmi3Instance c, fmi3Float64 z[], size_t n) {
    calculate(c);
    indicators(c, z);
    return OK;
}
fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance c, fmi3Float64 x[], size_t n) {
    for (size_t j = 0; j < n; j++) x[j] = 1.0;
    return OK;
}
fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance c, size_t *n) {
    *n = NZ;
    return OK;
}
fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance c, size_t *n) {
    *n = NX;
    return OK;
}
fmi3Status fmi3DoStep(fmi3Instance c, fmi3Float64 t, fmi3Float64 h, fmi3Boolean no_set,
                      fmi3Boolean *event_handling, fmi3Boolean *terminate,
                      fmi3Boolean *early_return, fmi3Float64 *last_time) {
    Model *m = c;
    do_step(m, t, h);
    *event_handling = false;
    *terminate = m->terminate;
    *early_return = m->early_return_allowed && m->time < t + h - EPS;
    *last_time = m->time;
    return m->discard ? fmi3Discard : OK;
}
#endif
