/* FMI 2.0 Model Exchange and Co-Simulation interface over fmu_core. */
#include <stdlib.h>

#include "fmi2Functions.h"
#include "fmu_core.h"

#define CORE(c) ((Core *)(c))
#define CHECK(c, fname, modes, iface)                                   \
    do {                                                                \
        int check_status_ = core_check(CORE(c), fname, modes, iface);  \
        if (check_status_ != CORE_OK) return (fmi2Status)check_status_; \
    } while (0)

typedef struct {
    fmi2CallbackLogger logger;
    fmi2ComponentEnvironment env;
} LogTarget;

/* The core passes a formatted message; FMI 2 loggers are printf-like, so it goes via "%s". */
static void log_fmi2(void *env, const char *instance_name, int status, const char *category,
                     const char *message) {
    LogTarget *target = (LogTarget *)env;
    target->logger(target->env, instance_name, (fmi2Status)status, category, "%s", message);
}

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }

const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
    CHECK(c, "fmi2SetDebugLogging", MODE_ANY, IFACE_ANY);
    return (fmi2Status)core_set_debug_logging(CORE(c), loggingOn, nCategories, categories);
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                              fmi2Boolean loggingOn) {
    LogTarget *target;
    Core *c;
    (void)fmuResourceLocation;
    (void)visible;
    if (functions == NULL || functions->logger == NULL) return NULL;
    if (instanceName == NULL || instanceName[0] == '\0') {
        functions->logger(functions->componentEnvironment, "", fmi2Error, "logStatusError",
                          "fmi2Instantiate: missing instance name");
        return NULL;
    }
    if (fmuType != fmi2ModelExchange && fmuType != fmi2CoSimulation) {
        functions->logger(functions->componentEnvironment, instanceName, fmi2Error,
                          "logStatusError", "fmi2Instantiate: unknown fmuType %d", (int)fmuType);
        return NULL;
    }
    /* The core keeps a pointer to the log target, which lives as long as the instance. */
    target = (LogTarget *)malloc(sizeof(LogTarget));
    if (target == NULL) return NULL;
    target->logger = functions->logger;
    target->env = functions->componentEnvironment;
    c = core_new(instanceName, fmuGUID, fmuType == fmi2CoSimulation, loggingOn, log_fmi2,
                 target);
    if (c == NULL) free(target);
    return c;
}

void fmi2FreeInstance(fmi2Component c) {
    if (c == NULL) return;
    free(CORE(c)->log_env);
    core_free(CORE(c));
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined,
                               fmi2Real tolerance, fmi2Real startTime,
                               fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    (void)toleranceDefined;
    (void)tolerance;
    (void)stopTimeDefined;
    (void)stopTime;
    CHECK(c, "fmi2SetupExperiment", MODE_INSTANTIATED, IFACE_ANY);
    return (fmi2Status)core_setup(CORE(c), startTime);
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    CHECK(c, "fmi2EnterInitializationMode", MODE_INSTANTIATED, IFACE_ANY);
    return (fmi2Status)core_enter_mode(CORE(c), MODE_INIT);
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    CHECK(c, "fmi2ExitInitializationMode", MODE_INIT, IFACE_ANY);
    return (fmi2Status)core_exit_init(CORE(c));
}

fmi2Status fmi2Terminate(fmi2Component c) {
    CHECK(c, "fmi2Terminate", MODE_EVENT | MODE_CONTINUOUS | MODE_STEP, IFACE_ANY);
    return (fmi2Status)core_enter_mode(CORE(c), MODE_TERMINATED);
}

fmi2Status fmi2Reset(fmi2Component c) {
    CHECK(c, "fmi2Reset", MODE_ANY, IFACE_ANY);
    return (fmi2Status)core_reset(CORE(c));
}

/* fmi2Get<TYPE> and fmi2Set<TYPE>; the core accessor checks references and values. */
#define GET_SET(TYPE, GET, SET)                                                           \
    fmi2Status fmi2Get##TYPE(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,  \
                             fmi2##TYPE value[]) {                                        \
        CHECK(c, "fmi2Get" #TYPE, MODE_AFTER_INIT, IFACE_ANY);                            \
        return (fmi2Status)GET(CORE(c), "fmi2Get" #TYPE, vr, nvr, value, nvr);            \
    }                                                                                     \
    fmi2Status fmi2Set##TYPE(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,  \
                             const fmi2##TYPE value[]) {                                  \
        CHECK(c, "fmi2Set" #TYPE, MODE_ANY, IFACE_ANY);                                   \
        return (fmi2Status)SET(CORE(c), "fmi2Set" #TYPE, vr, nvr, value, nvr);            \
    }

/* The model has Real variables only: every other type has no valid value reference. */
GET_SET(Real, core_get_real, core_set_real)
GET_SET(Integer, core_no_variables, core_no_variables)
GET_SET(Boolean, core_no_variables, core_no_variables)
GET_SET(String, core_no_variables, core_no_variables)

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    CHECK(c, "fmi2GetFMUstate", MODE_ANY, IFACE_ANY);
    return (fmi2Status)core_get_fmu_state(CORE(c), FMUstate);
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate) {
    CHECK(c, "fmi2SetFMUstate", MODE_ANY, IFACE_ANY);
    return (fmi2Status)core_set_fmu_state(CORE(c), FMUstate);
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    CHECK(c, "fmi2FreeFMUstate", MODE_ANY, IFACE_ANY);
    return (fmi2Status)core_free_fmu_state(CORE(c), FMUstate);
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size) {
    CHECK(c, "fmi2SerializedFMUstateSize", MODE_ANY, IFACE_ANY);
    return (fmi2Status)core_serialized_size(CORE(c), FMUstate, size);
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate,
                                 fmi2Byte serializedState[], size_t size) {
    CHECK(c, "fmi2SerializeFMUstate", MODE_ANY, IFACE_ANY);
    return (fmi2Status)core_serialize(CORE(c), FMUstate, (unsigned char *)serializedState,
                                      size);
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[],
                                   size_t size, fmi2FMUstate *FMUstate) {
    CHECK(c, "fmi2DeSerializeFMUstate", MODE_ANY, IFACE_ANY);
    return (fmi2Status)core_deserialize(CORE(c), (const unsigned char *)serializedState, size,
                                        FMUstate);
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[],
                                        size_t nUnknown, const fmi2ValueReference vKnown_ref[],
                                        size_t nKnown, const fmi2Real dvKnown[],
                                        fmi2Real dvUnknown[]) {
    CHECK(c, "fmi2GetDirectionalDerivative", MODE_AFTER_INIT, IFACE_ANY);
    return (fmi2Status)core_directional(CORE(c), vUnknown_ref, nUnknown, vKnown_ref, nKnown,
                                        dvKnown, dvUnknown);
}

/* ---- Model Exchange ------------------------------------------------------------------ */

fmi2Status fmi2EnterEventMode(fmi2Component c) {
    CHECK(c, "fmi2EnterEventMode", MODE_EVENT | MODE_CONTINUOUS, IFACE_ME);
    return (fmi2Status)core_enter_mode(CORE(c), MODE_EVENT);
}

fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *eventInfo) {
    CHECK(c, "fmi2NewDiscreteStates", MODE_EVENT, IFACE_ME);
    if (eventInfo == NULL) {
        core_log(CORE(c), CORE_ERROR, "fmi2NewDiscreteStates: NULL eventInfo");
        return fmi2Error;
    }
    eventInfo->newDiscreteStatesNeeded = fmi2False;
    eventInfo->terminateSimulation = fmi2False;
    eventInfo->nominalsOfContinuousStatesChanged = fmi2False;
    eventInfo->valuesOfContinuousStatesChanged = fmi2False;
    eventInfo->nextEventTimeDefined = fmi2False;
    eventInfo->nextEventTime = 0.0;
    return (fmi2Status)core_update_discrete(CORE(c), "fmi2NewDiscreteStates");
}

fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c) {
    CHECK(c, "fmi2EnterContinuousTimeMode", MODE_EVENT, IFACE_ME);
    return (fmi2Status)core_enter_mode(CORE(c), MODE_CONTINUOUS);
}

fmi2Status fmi2CompletedIntegratorStep(fmi2Component c,
                                       fmi2Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi2Boolean *enterEventMode,
                                       fmi2Boolean *terminateSimulation) {
    (void)noSetFMUStatePriorToCurrentPoint;
    CHECK(c, "fmi2CompletedIntegratorStep", MODE_CONTINUOUS, IFACE_ME);
    if (enterEventMode == NULL || terminateSimulation == NULL) {
        core_log(CORE(c), CORE_ERROR, "fmi2CompletedIntegratorStep: NULL pointer");
        return fmi2Error;
    }
    *enterEventMode = fmi2False;
    *terminateSimulation = fmi2False;
    return (fmi2Status)core_completed_step(CORE(c));
}

fmi2Status fmi2SetTime(fmi2Component c, fmi2Real time) {
    CHECK(c, "fmi2SetTime", MODE_EVENT | MODE_CONTINUOUS, IFACE_ME);
    return (fmi2Status)core_set_time(CORE(c), time);
}

fmi2Status fmi2SetContinuousStates(fmi2Component c, const fmi2Real x[], size_t nx) {
    CHECK(c, "fmi2SetContinuousStates", MODE_EVENT | MODE_CONTINUOUS, IFACE_ME);
    return (fmi2Status)core_set_states(CORE(c), "fmi2SetContinuousStates", x, nx);
}

fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real derivatives[], size_t nx) {
    CHECK(c, "fmi2GetDerivatives", MODE_AFTER_INIT, IFACE_ME);
    return (fmi2Status)core_get_derivatives(CORE(c), "fmi2GetDerivatives", derivatives, nx);
}

fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real eventIndicators[], size_t ni) {
    (void)eventIndicators;
    CHECK(c, "fmi2GetEventIndicators", MODE_AFTER_INIT, IFACE_ME);
    return (fmi2Status)core_get_event_indicators(CORE(c), "fmi2GetEventIndicators", ni);
}

fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t nx) {
    CHECK(c, "fmi2GetContinuousStates", MODE_AFTER_INIT, IFACE_ME);
    return (fmi2Status)core_get_states(CORE(c), "fmi2GetContinuousStates", x, nx);
}

fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component c, fmi2Real x_nominal[], size_t nx) {
    CHECK(c, "fmi2GetNominalsOfContinuousStates", MODE_ANY, IFACE_ME);
    return (fmi2Status)core_get_nominals(CORE(c), "fmi2GetNominalsOfContinuousStates",
                                         x_nominal, nx);
}

/* ---- Co-Simulation ------------------------------------------------------------------- */

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                       size_t nvr, const fmi2Integer order[],
                                       const fmi2Real value[]) {
    (void)vr;
    (void)nvr;
    (void)order;
    (void)value;
    CHECK(c, "fmi2SetRealInputDerivatives", MODE_ANY, IFACE_CS);
    return (fmi2Status)core_unsupported(CORE(c), "fmi2SetRealInputDerivatives");
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                        size_t nvr, const fmi2Integer order[],
                                        fmi2Real value[]) {
    (void)vr;
    (void)nvr;
    (void)order;
    (void)value;
    CHECK(c, "fmi2GetRealOutputDerivatives", MODE_ANY, IFACE_CS);
    return (fmi2Status)core_unsupported(CORE(c), "fmi2GetRealOutputDerivatives");
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint,
                      fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentCommunicationPoint) {
    (void)noSetFMUStatePriorToCurrentCommunicationPoint;
    CHECK(c, "fmi2DoStep", MODE_STEP, IFACE_CS);
    return (fmi2Status)core_do_step(CORE(c), currentCommunicationPoint, communicationStepSize);
}

fmi2Status fmi2CancelStep(fmi2Component c) {
    CHECK(c, "fmi2CancelStep", MODE_ANY, IFACE_CS);
    return (fmi2Status)core_unsupported(CORE(c), "fmi2CancelStep (doStep never returns Pending)");
}

/* doStep always completes synchronously, so the status queries have fixed answers: VALUE
 * for the one status kind AVAILABLE, none for the others. */
#define STATUS(NAME, TYPE, AVAILABLE, VALUE)                                              \
    fmi2Status NAME(fmi2Component c, const fmi2StatusKind s, TYPE *value) {               \
        CHECK(c, #NAME, MODE_ANY, IFACE_CS);                                              \
        if (s != AVAILABLE || value == NULL) {                                            \
            core_log(CORE(c), CORE_DISCARD, #NAME ": only " #AVAILABLE " is available");  \
            return fmi2Discard;                                                           \
        }                                                                                 \
        *value = VALUE;                                                                   \
        return fmi2OK;                                                                    \
    }
/* FMI 2 defines no status kind of these types. */
#define NO_STATUS(NAME, TYPE, WHAT)                                                       \
    fmi2Status NAME(fmi2Component c, const fmi2StatusKind s, TYPE *value) {               \
        (void)s;                                                                          \
        (void)value;                                                                      \
        CHECK(c, #NAME, MODE_ANY, IFACE_CS);                                              \
        core_log(CORE(c), CORE_DISCARD, #NAME ": no " WHAT " status is available");       \
        return fmi2Discard;                                                               \
    }

STATUS(fmi2GetStatus, fmi2Status, fmi2DoStepStatus, fmi2OK)
STATUS(fmi2GetRealStatus, fmi2Real, fmi2LastSuccessfulTime, CORE(c)->s.r[VR_TIME])
STATUS(fmi2GetBooleanStatus, fmi2Boolean, fmi2Terminated, fmi2False)
NO_STATUS(fmi2GetIntegerStatus, fmi2Integer, "integer")
NO_STATUS(fmi2GetStringStatus, fmi2String, "string")
